"""POST /api/analysis/equilibrium on a bare app holding only the analysis router.

Oracle for ``feasible``: an independent LP over per-corner friction-pyramid forces.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from server.api.analysis import router

TOL = {
    # argmin from the API vs the lever-arm rule F h/(m g): Newton to ~1e-12 m, the
    # issue allows 1 mm
    "argmin_m": 1e-3,
}
URL = "/api/analysis/equilibrium"
G = 9.81
EYE = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
WALL = [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]  # normal = −x


@pytest.fixture(scope="module")
def client() -> TestClient:
    app = FastAPI()
    app.include_router(router)
    return TestClient(app, raise_server_exceptions=False)


def foot(name: str, y: float, **kw: Any) -> dict[str, Any]:
    out = {
        "name": name,
        "position": [0.0, y, 0.0],
        "rotation": EYE,
        "half_extents": [0.105, 0.065],
        "friction": 0.7,
        "min_normal_force": 50.0,
        "max_normal_force": None,
    }
    out.update(kw)
    return out


def body(**kw: Any) -> dict[str, Any]:
    out: dict[str, Any] = {
        "contacts": [foot("lf", 0.1), foot("rf", -0.1)],
        "mass": 90.0,
        "com": [0.0, 0.0, 0.9],
        "interaction_wrenches": [],
    }
    out.update(kw)
    return out


def oracle_feasible(b: dict[str, Any]) -> bool:
    """Corner-force LP: per-corner pyramid forces balancing gravity and F_int."""
    cols, ub, rhs = [], [], []
    n = 12 * len(b["contacts"])
    for i, c in enumerate(b["contacts"]):
        rot, pos = np.array(c["rotation"]), np.array(c["position"])
        hx, hy = c["half_extents"]
        for j, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
            p = pos + rot @ np.array([sx * hx, sy * hy, 0.0])
            skew = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
            cols.append(np.vstack([rot, skew @ rot]))
            k = 12 * i + 3 * j
            for axis in (0, 1):
                for sign in (1.0, -1.0):
                    row = np.zeros(n)
                    row[k + axis], row[k + 2] = sign, -c["friction"]
                    ub.append(row)
                    rhs.append(0.0)
        total = np.zeros(n)
        total[12 * i + 2 : 12 * i + 12 : 3] = 1.0
        ub.append(-total)
        rhs.append(-c["min_normal_force"])
        if c["max_normal_force"] is not None:
            ub.append(total)
            rhs.append(c["max_normal_force"])
    weight = b["mass"] * G
    cx, cy, _ = b["com"]
    need = np.array([0.0, 0.0, weight, weight * cy, -weight * cx, 0.0])
    for w in b["interaction_wrenches"]:
        p, f = np.array(w["point"], dtype=float), np.array(w["force"], dtype=float)
        t = np.array(w.get("torque", (0.0, 0.0, 0.0)), dtype=float)
        need -= np.r_[f, t + np.cross(p, f)]
    # In units of the weight; HiGHS' simplex can stop undecided (status 4) on
    # nearly coincident contacts, its interior point method then decides.
    scale = max(weight, 1e-9)
    for method in ("highs-ds", "highs-ipm"):
        res = linprog(
            np.zeros(n),
            A_ub=np.array(ub),
            b_ub=np.array(rhs) / scale,
            A_eq=np.hstack(cols),
            b_eq=need / scale,
            bounds=(None, None),
            method=method,
        )
        if res.status in (0, 2):
            return res.status == 0
    raise AssertionError(f"oracle LP undecided: {res.message}")


def test_two_feet_centred(client: TestClient) -> None:
    r = client.post(URL, json=body())
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["feasible"] and out["exact_feasible"] and out["giwc_feasible"]
    assert out["margin"] > 0 and out["potential"] > 0 and out["num_faces"] >= 16
    assert np.allclose(out["optimal_com_xy"], [0.0, 0.0], atol=1e-6)
    assert len(out["static_com_polygon"]) >= 3
    assert out["gradient"] is not None and np.allclose(out["gradient"], 0.0, atol=1e-9)


def test_com_outside_is_infeasible_with_null_potential(client: TestClient) -> None:
    out = client.post(URL, json=body(com=[0.3, 0.0, 0.9])).json()
    assert not out["feasible"] and not out["giwc_feasible"]
    assert out["potential"] is None and out["gradient"] is None and out["margin"] < 0
    assert out["optimal_com_xy"] is not None  # the stance itself is fine


def test_feasible_is_exact_where_the_fast_giwc_is_conservative(
    client: TestClient,
) -> None:
    # exact y-limit 0.1537 m (the light foot's 50 N at its outer edge); the fast
    # GIWC puts that 50 N at the sole centre: limit 0.1500 m
    out = client.post(URL, json=body(com=[0.0, 0.152, 0.9])).json()
    assert out["feasible"] and out["exact_feasible"]
    assert out["giwc_feasible"] is False and out["potential"] is None
    out = client.post(URL, json=body(com=[0.0, 0.152, 0.9], method="exact")).json()
    assert out["giwc_feasible"] is True


def test_feasible_matches_oracle_with_hand_and_push(client: TestClient) -> None:
    hand = {
        "name": "rh",
        "position": [0.5, -0.3, 1.0],
        "rotation": WALL,
        "half_extents": [0.04, 0.04],
        "friction": 0.7,
        "min_normal_force": 10.0,
        "max_normal_force": 100.0,
    }
    rng = np.random.default_rng(9)
    agree = 0
    for _ in range(25):
        b = body(
            contacts=[foot("lf", 0.1), foot("rf", -0.1), hand],
            com=[*rng.uniform(-0.2, 0.35, 2).tolist(), 0.9],
            interaction_wrenches=[
                {
                    "point": [0.3, 0.2, 1.1],
                    "force": rng.normal(0, 60, 3).tolist(),
                    "torque": [0.0, 0.0, 0.0],
                }
            ],
        )
        r = client.post(URL, json=b)
        assert r.status_code == 200, r.text
        assert r.json()["feasible"] == oracle_feasible(b)
        agree += 1
    assert agree == 25


def test_push_moves_optimum_by_lever_arm(client: TestClient) -> None:
    force, height = -120.0, 1.0  # the robot pushes a table: F on it points back
    b = body(
        interaction_wrenches=[{"point": [0.4, 0.0, height], "force": [force, 0, 0]}]
    )
    out = client.post(URL, json=b).json()
    expected = -force * height / (90.0 * G)
    assert abs(out["optimal_com_xy"][0] - expected) < TOL["argmin_m"]


def _detail(r: Any) -> str:
    return json.dumps(r.json()["detail"])


INVALID = [
    (body(extra=1), "extra"),
    (body(mass=0.0), "mass"),
    (body(mass=2000.0), "mass"),
    (body(com=[0.0, 0.0]), "com"),
    (body(com=[0.0, 1000.0, 0.9]), "com"),
    (body(contacts=[]), "contacts"),
    (body(contacts=[foot(f"c{i}", 0.1 * i) for i in range(9)]), "contacts"),
    (body(contacts=[foot("lf", 0.1), foot("lf", -0.1)]), "distinct"),
    (body(contacts=[foot("lf", 0.1, friction=0.0)]), "friction"),
    (body(contacts=[foot("lf", 0.1, rotation=[[1, 0, 0], [0, 1, 0]])]), "rotation"),
    (
        body(contacts=[foot("lf", 0.1, rotation=[[1, 0, 0], [0, 1, 0], [0, 0, -1]])]),
        "det",
    ),
    (
        body(contacts=[foot("lf", 0.1, rotation=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]])]),
        "orthonormal",
    ),
    (body(contacts=[foot("lf", 0.1, max_normal_force=10.0)]), "max_normal_force"),
    (body(contacts=[foot("lf", 0.1, half_extents=[-0.1, 0.05])]), "half_extents"),
    (body(contacts=[foot("lf", 0.1, torsion="none")]), "torsion"),
    (body(contacts=[foot("lf", 0.1, colour="red")]), "colour"),
    (body(interaction_wrenches=[{"point": [0, 0, 1], "force": [1e9, 0, 0]}]), "force"),
    (body(interaction_wrenches=[{"point": [0, 0, 1]}]), "force"),
    (body(method="slow"), "method"),
    (
        body(method="exact", contacts=[foot(f"c{i}", 0.3 * i) for i in range(3)]),
        "at most 2",
    ),
    (body(mass="heavy"), "mass"),
]


@pytest.mark.parametrize(("payload", "word"), INVALID)
def test_invalid_bodies_give_422_naming_the_problem(
    client: TestClient, payload: dict[str, Any], word: str
) -> None:
    r = client.post(URL, json=payload)
    assert r.status_code == 422, r.text
    assert word in _detail(r)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers_are_refused(client: TestClient, literal: str) -> None:
    text = json.dumps(body()).replace('"mass": 90.0', f'"mass": {literal}')
    r = client.post(URL, content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert "mass" in _detail(r) and "finite" in _detail(r)
    text = json.dumps(body()).replace("0.7", literal, 1)
    r = client.post(URL, content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422 and "friction" in _detail(r)


def test_malformed_json_is_422(client: TestClient) -> None:
    r = client.post(
        URL, content="{not json", headers={"content-type": "application/json"}
    )
    assert r.status_code == 422


numbers = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, min_value=-200, max_value=200),
    st.sampled_from([0.0, 1e6, -1e6]),
)
vec3 = st.lists(numbers, min_size=2, max_size=4)
unit = st.floats(-1.0, 1.0)


@st.composite
def fuzz_bodies(draw: st.DrawFn) -> tuple[dict[str, Any], bool]:
    """A random stance, valid unless one field was corrupted (flag returned)."""
    contacts = []
    for i in range(draw(st.integers(1, 4))):
        angle = draw(st.floats(-0.5, 0.5))
        ca, sa = math.cos(angle), math.sin(angle)
        contacts.append(
            foot(
                f"c{i}",
                draw(st.floats(-0.3, 0.3)),
                position=[draw(unit) * 0.3, draw(unit) * 0.3, draw(unit) * 0.05],
                rotation=[[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]],
                friction=draw(st.floats(0.1, 1.5)),
                min_normal_force=draw(st.floats(0.0, 60.0)),
                max_normal_force=draw(st.one_of(st.none(), st.floats(100.0, 900.0))),
            )
        )
    b = body(
        contacts=contacts,
        mass=draw(st.floats(1.0, 150.0)),
        com=[draw(unit) * 0.3, draw(unit) * 0.3, 0.9],
        interaction_wrenches=[
            {"point": [0.3, 0.0, 1.0], "force": [draw(unit) * 80, 0.0, draw(unit) * 80]}
            for _ in range(draw(st.integers(0, 2)))
        ],
    )
    corrupt = draw(st.integers(0, 5))
    if corrupt == 1:
        b["contacts"][0][draw(st.sampled_from(["rotation", "position"]))] = draw(
            st.lists(vec3, min_size=2, max_size=4)
        )
    elif corrupt == 2:
        key = draw(
            st.sampled_from(["friction", "min_normal_force", "max_normal_force"])
        )
        b["contacts"][0][key] = draw(numbers)
    elif corrupt == 3:
        b["mass"] = draw(numbers)
    elif corrupt == 4:
        b["com"] = draw(vec3)
    return b, corrupt != 0


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(case=fuzz_bodies())
def test_fuzzed_bodies_never_give_500(
    client: TestClient, case: tuple[dict[str, Any], bool]
) -> None:
    payload, corrupted = case
    r = client.post(URL, json=payload)
    assert r.status_code in (200, 422), r.text
    if not corrupted:
        assert r.status_code == 200, r.text
    if r.status_code == 200:
        out = r.json()
        floats = [out["margin"], out["potential"], out["characteristic_length"]]
        assert all(v is None or math.isfinite(v) for v in floats)
        assert out["feasible"] == oracle_feasible(payload)


def test_a_server_bug_is_a_500_and_a_refused_stance_a_422(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A client error (the stance is refused) answers 422; anything else is the
    server's fault: 500 (the server logs its traceback), never dressed up as 422."""
    import server.api.analysis as analysis

    def broken(_: object) -> None:
        raise ZeroDivisionError("injected server bug")

    monkeypatch.setattr(analysis, "_analyse", broken)
    r = client.post(URL, json=body())
    assert r.status_code == 500

    def refused(_: object) -> None:
        raise analysis.ContactError("contacts[0]: friction must be > 0")

    monkeypatch.setattr(analysis, "_analyse", refused)
    r = client.post(URL, json=body())
    assert r.status_code == 422 and "friction" in r.json()["detail"]
