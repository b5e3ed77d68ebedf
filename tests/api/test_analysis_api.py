"""POST /api/analysis/equilibrium on a bare app holding only the analysis router.

Oracle for ``feasible``: an independent LP over per-corner friction-pyramid forces.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from server.api.analysis import MAX_BOUNDED_CONTACTS, router
from server.api.analysis_pool import AnalysisPool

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
    (
        body(
            contacts=[
                foot(f"c{i}", 0.3 * i, max_normal_force=500.0)
                for i in range(MAX_BOUNDED_CONTACTS + 1)
            ]
        ),
        f"at most {MAX_BOUNDED_CONTACTS} contacts may have max_normal_force",
    ),
    (body(contacts=[foot(f"c{i}", 0.3 * i) for i in range(9)]), "at most 8"),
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


def _bug(_: object) -> None:
    """A worker target with a server bug."""
    raise ZeroDivisionError("injected server bug")


def _refused(_: object) -> None:
    """A worker target refusing the stance (a client error)."""
    from server.core.errors import ContactError

    raise ContactError("contacts[0]: friction must be > 0")


def _sleepy(_: object) -> None:
    """A worker target that outlasts any time limit."""
    time.sleep(120.0)


def _app_with(pool: AnalysisPool) -> TestClient:
    app = FastAPI()
    app.include_router(router)
    app.state.analysis_pool = pool
    return TestClient(app, raise_server_exceptions=False)


def test_a_server_bug_is_a_500_and_a_refused_stance_a_422() -> None:
    """A client error (the stance is refused) answers 422; anything else is the
    server's fault: 500 (the server logs its traceback), never dressed up as 422.
    Both raised in a real worker process of the pool."""
    for target, code, word in (
        ("_bug", 500, None),
        ("_refused", 422, "friction"),
    ):
        pool = AnalysisPool(f"{__name__}:{target}", workers=1, waiting=0, timeout=30)
        try:
            r = _app_with(pool).post(URL, json=body())
            assert r.status_code == code, r.text
            if word is not None:
                assert word in r.json()["detail"]
            assert len(pool.pids) == 1  # the worker lives on after an error
        finally:
            pool.close()


def _pid_alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_an_analysis_over_its_time_is_stopped_and_its_worker_killed() -> None:
    pool = AnalysisPool(f"{__name__}:_sleepy", workers=1, waiting=1, timeout=1.0)
    client = _app_with(pool)
    try:
        answers: list[tuple[int, float, Any]] = []

        def call() -> None:
            start = time.monotonic()
            r = client.post(URL, json=body())
            answers.append((r.status_code, time.monotonic() - start, r))

        first = threading.Thread(target=call)
        first.start()
        assert wait_until(lambda: len(pool.pids) == 1, 60.0)  # started, running
        worker = pool.pids[0]
        second = threading.Thread(target=call)  # waits in the queue
        second.start()
        time.sleep(0.2)
        start = time.monotonic()
        busy = client.post(URL, json=body())  # workers busy, queue full
        assert busy.status_code == 429 and time.monotonic() - start < 1.0
        assert 1 <= int(busy.headers["retry-after"]) <= 2
        first.join(60)
        second.join(60)
        codes = sorted(code for code, _, _ in answers)
        assert codes == [504, 504], [r.text for _, _, r in answers]
        assert "longer than 1 s" in answers[0][2].json()["detail"]
        assert not _pid_alive(worker)  # killed: its CPU is free
        assert pool.pids == [] and pool.timeouts == 2 and pool.refused == 1
    finally:
        pool.close()


def test_a_bare_router_runs_the_real_analysis_in_a_worker(client: TestClient) -> None:
    """The router alone (this module's app) uses a pool of its own: the
    analysis runs in another process, so this one's monkeypatching cannot
    reach it, and the answer still comes."""
    r = client.post(URL, json=body())
    assert r.status_code == 200
    from server.api import analysis

    pool = analysis._default
    assert pool is not None and pool.pids and os.getpid() not in pool.pids


def wait_until(check: Any, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if check():
            return True
        time.sleep(0.05)
    return check()
