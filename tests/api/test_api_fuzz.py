"""Bad input gets a clear error and changes nothing — fuzzed over every endpoint.

One real lab (uvicorn + simulation thread + viser) per module, **paused**, so
simulated time does not move: any request answered 4xx must leave the
simulation's state exactly as it was (time, step, pause, pacing, controller mode
and gains, forces, moves, contacts, scenario, pose). No request may get a 5xx.

The endpoint list comes from ``app.openapi()``, so a new route is fuzzed without
touching this file (and :data:`VALID_BODIES` names the body it starts from;
a route without one fails :func:`test_every_route_is_covered`). Bodies are sent
as raw bytes: Python's JSON reader accepts ``NaN`` and ``Infinity`` tokens, so
they reach the validation layer as they would from any client.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.api.body_limit import MAX_BODY_BYTES
from server.scenarios.loading import scenario_names
from server.sim.commands import (
    Command,
    LoadScenario,
    Reset,
    SetPaused,
    SetRealtimeFactor,
)
from server.sim.handle import SimulationHandle
from server.sim.loop import Simulation
from tests.conftest import RunningLab

VALID_BODIES: dict[tuple[str, str], dict[str, Any] | None] = {
    ("POST", "/api/reset"): {},
    ("POST", "/api/pause"): {},
    ("POST", "/api/resume"): {},
    ("POST", "/api/simulation"): {"realtime_factor": 1.0},
    ("POST", "/api/controller"): {"mode": "giwc", "gains": {"com_damping_xy": 1.0}},
    ("POST", "/api/forces"): {
        "body": "torso",
        "force": [10.0, 0.0, 0.0],
        "point": [0.0, 0.0, 0.0],
        "duration": 0.1,
    },
    ("POST", "/api/contacts/switch"): {"configuration": ["left_foot", "right_foot"]},
    ("POST", "/api/end_effectors/move"): {
        "end_effector": "right_hand",
        "target": [0.3, -0.3, 1.0],
        "duration": 1.0,
    },
    ("POST", "/api/scenario"): {"name": "standing"},
    ("DELETE", "/api/forces"): {},
    ("POST", "/api/analysis/equilibrium"): {
        "contacts": [
            {
                "name": "left_foot",
                "position": [0.0, 0.1, 0.0],
                "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                "half_extents": [0.1, 0.06],
                "friction": 0.7,
            }
        ],
        "mass": 90.0,
        "com": [0.0, 0.1, 0.9],
    },
}
"""A valid body per route that takes one; mutations start from these."""

NASTY_SCALARS: list[Any] = [
    None,
    True,
    0,
    -1,
    2**63,
    10**30,
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    float("-inf"),
    "",
    "x" * 5000,
    "../x",
    "/etc/passwd",
    "..\\..\\boot.ini",
    "standing/../standing",
    "standing.toml",
    "%2e%2e%2fx",
    "standing\x00",
    "Ünïcödé ☃",
    "left_foot",
    "torso",
    [],
    {},
    [float("nan"), 0.0, 0.0],
    [1e308, 1e308, 1e308],
    [0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0],
    ["a", "b", "c"],
    {"unknown": 1},
]
"""Values for any field: wrong types, non-finite, huge, empty, path-like names."""

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats()  # NaN and infinities included
    | st.text(max_size=12),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(st.text(max_size=12), children, max_size=4)
    ),
    max_leaves=12,
)


def routes(app: Any) -> list[tuple[str, str]]:
    out = []
    for path, item in app.openapi()["paths"].items():
        for method in item:
            out.append((method.upper(), path))
    return sorted(out)


def fingerprint(sim: SimulationHandle) -> tuple:
    """Everything a request could change (read in the simulation, paused)."""
    return sim.run(Fingerprint())


@dataclass(frozen=True)
class Fingerprint(Command[tuple]):
    """A test-only command: reads the loop's own state, in its thread."""

    def apply(self, sim: Simulation) -> tuple:
        return _fingerprint(sim)


def _fingerprint(sim: Simulation) -> tuple:
    snap = sim.snapshot
    ctrl = sim.balance_controller
    return (
        snap.time,
        snap.step,
        snap.status,
        sim.paused,
        sim.target_rtf,
        sim.scenario,
        sim.models.variant,
        ctrl.mode,
        tuple(sorted(asdict(ctrl.gains).items())),
        tuple(repr(f) for f in sim.forces.active),
        sim.moves.moving,
        tuple(ctrl.balancing),
        tuple(ctrl.interacting),
        ctrl.switch is None,
        snap.base_position.tobytes(),
        snap.joint_angles.tobytes(),
    )


class Fuzzer:
    """Sends one request, checks the answer, restores the lab if it was accepted."""

    def __init__(self, lab: RunningLab) -> None:
        self.lab = lab
        self.sim = lab.lab.sim
        # a script of the lab's user: its state-changing requests carry the
        # custom header, so bodiless and oddly typed ones reach the routes
        # (server/api/request_guard.py; tests/api/test_request_guard.py)
        self.client = httpx.Client(
            base_url=lab.api_url,
            timeout=30.0,
            headers={"X-Requested-With": "balance-lab-fuzz"},
        )
        self.restore()

    def restore(self) -> None:
        if self.sim.snapshot.scenario != "standing":
            self.sim.run(LoadScenario("standing"), timeout=60.0)
        for command in (Reset(), SetRealtimeFactor(1.0), SetPaused(True)):
            self.sim.run(command)
        self.before = fingerprint(self.sim)

    def send(
        self,
        method: str,
        path: str,
        content: bytes | Iterator[bytes] | None = None,
        headers: dict[str, str] | None = None,
        **kwargs: Any,
    ) -> httpx.Response:
        if content is not None:
            headers = {"content-type": "application/json", **(headers or {})}
        response = self.client.request(
            method, path, content=content, headers=headers, **kwargs
        )
        shown = content[:200] if isinstance(content, bytes) else content
        request = f"{method} {path} {shown!r}"
        assert response.status_code < 500, (request, response.text[:500])
        if response.status_code >= 400:
            detail = response.json().get("detail")
            assert isinstance(detail, str) and detail, (request, response.text)
            assert fingerprint(self.sim) == self.before, (request, response.text)
        else:
            self.restore()
        return response


def encode(body: Any) -> bytes:
    """JSON text, NaN and Infinity written as the bare tokens some clients send."""
    return json.dumps(body, allow_nan=True).encode()


@pytest.fixture(scope="module")
def fuzzer(running_lab: RunningLab) -> Iterator[Fuzzer]:
    fz = Fuzzer(running_lab)
    yield fz
    fz.client.close()
    running_lab.lab.sim.run(SetPaused(False))


FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,  # the same examples each run: a failure reproduces
)


def test_every_route_is_covered(fuzzer: Fuzzer) -> None:
    app = fuzzer.lab.lab.app
    spec = app.openapi()
    for method, path in routes(app):
        op = spec["paths"][path][method.lower()]
        if "requestBody" in op:
            assert (method, path) in VALID_BODIES, f"add a valid body for {path}"


@FUZZ
@given(data=st.data())
def test_arbitrary_json_on_every_route(fuzzer: Fuzzer, data: st.DataObject) -> None:
    method, path = data.draw(st.sampled_from(routes(fuzzer.lab.lab.app)))
    if (method, path) == ("POST", "/api/scenario"):
        body = data.draw(st.fixed_dictionaries({"name": json_values}) | json_values)
    else:
        body = data.draw(json_values)
    fuzzer.send(method, path, content=encode(body))


@FUZZ
@given(data=st.data())
def test_one_bad_field_in_a_valid_body(fuzzer: Fuzzer, data: st.DataObject) -> None:
    (method, path), valid = data.draw(st.sampled_from(sorted(VALID_BODIES.items())))
    body = json.loads(json.dumps(valid))
    # walk to a random field (nested dicts and lists) and replace it
    parent: Any = body
    keys = list(parent) if isinstance(parent, dict) else []
    if not keys or data.draw(st.booleans(), label="add an unknown field"):
        parent[data.draw(st.sampled_from(["bogus", "__proto__", "../x"]))] = 1
    else:
        key = data.draw(st.sampled_from(keys))
        while (
            isinstance(parent[key], dict | list)
            and parent[key]
            and data.draw(st.booleans(), label="descend")
        ):
            parent = parent[key]
            key = data.draw(
                st.sampled_from(
                    list(parent) if isinstance(parent, dict) else range(len(parent))
                )
            )
        parent[key] = data.draw(st.sampled_from(NASTY_SCALARS) | json_values)
    fuzzer.send(method, path, content=encode(body))


@FUZZ
@given(
    route=st.sampled_from([("GET", "/api/state"), ("GET", "/api/contacts")]),
    params=st.dictionaries(st.text(max_size=8), st.text(max_size=20), max_size=3),
)
def test_query_strings_are_harmless(
    fuzzer: Fuzzer, route: tuple[str, str], params: dict[str, str]
) -> None:
    assert fuzzer.send(*route, params=params).status_code == 200


@pytest.mark.parametrize(
    ("path", "raw"),
    [
        ("/api/forces", b'{"body": "torso", "force": [NaN, 0, 0]}'),
        ("/api/forces", b'{"body": "torso", "force": [Infinity, 0, 0]}'),
        ("/api/forces", b'{"body": "torso", "force": [0, 0, 1e999]}'),
        (
            "/api/forces",
            b'{"body": "torso", "force": [10, 0, 0], "point": [-1e400,0,0]}',
        ),
        ("/api/forces", b'{"body": "torso", "force": [10, 0, 0], "duration": NaN}'),
        ("/api/simulation", b'{"realtime_factor": NaN}'),
        ("/api/simulation", b'{"realtime_factor": -Infinity}'),
        ("/api/simulation", b'{"realtime_factor": 1' + b"0" * 5000 + b"}"),
        ("/api/controller", b'{"gains": {"com_stiffness_xy": NaN}}'),
        ("/api/controller", b'{"gains": {"com_stiffness_xy": 1e308}}'),
        (
            "/api/end_effectors/move",
            b'{"end_effector": "right_hand", "target": [NaN, 0, 1], "duration": 1}',
        ),
        (
            "/api/end_effectors/move",
            b'{"end_effector": "right_hand", "target": [1e300, 0, 1], "duration": 1}',
        ),
        ("/api/analysis/equilibrium", b'{"contacts": [], "mass": NaN, "com": [0,0,1]}'),
        ("/api/reset", b"[" * 20000 + b"]" * 20000),
        ("/api/forces", b'{"body": ' * 5000 + b"1" + b"}" * 5000),
        ("/api/forces", b"\xff\xfe\x00garbage"),
        ("/api/forces", b"not json at all"),
        ("/api/forces", b""),
        ("/api/scenario", b'{"name": "\\u0000"}'),
    ],
)
def test_raw_bodies_are_refused(fuzzer: Fuzzer, path: str, raw: bytes) -> None:
    response = fuzzer.send("POST", path, content=raw)
    assert 400 <= response.status_code < 500, response.text[:300]


@pytest.mark.parametrize(
    "name",
    [
        "../x",
        "/etc/passwd",
        "..",
        "standing/../standing",
        "standing.toml",
        "STANDING",
        "scenarios/standing",
        "~/standing",
        "nope",
        "",
        "x" * 65,
    ],
)
def test_path_like_scenario_names_are_refused_listing_the_valid_ones(
    fuzzer: Fuzzer, name: str
) -> None:
    response = fuzzer.send("POST", "/api/scenario", content=encode({"name": name}))
    assert response.status_code == 422
    detail = response.json()["detail"]
    if len(name) <= 64:
        assert all(valid in detail for valid in scenario_names()), detail
    else:
        assert "64" in detail, detail


@pytest.mark.parametrize(
    ("path", "body", "valid_names"),
    [
        ("/api/forces", {"body": "tail", "force": [1, 0, 0]}, ["right_hand", "torso"]),
        ("/api/controller", {"mode": "pid"}, ["giwc", "com_compliance"]),
        ("/api/controller", {"gains": {"kp": 1.0}}, ["com_stiffness_xy"]),
        ("/api/contacts/switch", {"configuration": ["nose"]}, ["left_foot"]),
        (
            "/api/end_effectors/move",
            {"end_effector": "tail", "target": [0, 0, 1], "duration": 1},
            ["right_hand"],
        ),
        ("/api/simulation", {"realtime_factor": 1e9}, ["100"]),
        ("/api/simulation", {"speed": 1}, ["realtime_factor"]),
    ],
)
def test_unknown_names_are_refused_naming_the_valid_ones(
    fuzzer: Fuzzer, path: str, body: dict, valid_names: list[str]
) -> None:
    response = fuzzer.send("POST", path, content=encode(body))
    assert response.status_code == 422
    for valid in valid_names:
        assert valid in response.json()["detail"], response.json()["detail"]


def test_oversized_bodies_get_413(fuzzer: Fuzzer) -> None:
    big = encode({"name": "x" * (MAX_BODY_BYTES + 1)})
    response = fuzzer.send("POST", "/api/scenario", content=big)
    assert response.status_code == 413 and "64 KiB" in response.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: chunked transfer
        yield b'{"name": "'
        for _ in range(MAX_BODY_BYTES // 1024 + 2):
            yield b"x" * 1024
        yield b'"}'

    response = fuzzer.send(
        "POST", "/api/scenario", content=chunks(), headers={"content-type": "json"}
    )
    assert response.status_code == 413
    # a declared length that lies (httpx refuses to send one): raw socket
    before = fingerprint(fuzzer.sim)
    port = fuzzer.lab.config.api_port
    for declared in (b"9" * 20, b"-5", b"abc"):
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(
                b"POST /api/reset HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Type: application/json\r\nContent-Length: "
                + declared
                + b"\r\n\r\n{}"
            )
            status_line = sock.recv(4096).split(b"\r\n", 1)[0]
        status = int(status_line.split()[1])
        assert 400 <= status < 500, (declared, status_line)
    assert fingerprint(fuzzer.sim) == before
    # just under the limit is read (and refused for its content, not its size)
    near = encode({"name": "x" * (MAX_BODY_BYTES - 100)})
    assert fuzzer.send("POST", "/api/scenario", content=near).status_code == 422


@pytest.mark.parametrize(
    ("path", "raw"),
    [
        ("/api/controller", b'{"gains": {"com_stiffness_xy": true}}'),
        ("/api/controller", b'{"gains": {"com_stiffness_xy": "1500"}}'),
        ("/api/simulation", b'{"realtime_factor": "2"}'),
        ("/api/simulation", b'{"realtime_factor": true}'),
        ("/api/forces", b'{"body": "torso", "force": ["10", 0, 0]}'),
        ("/api/forces", b'{"body": "torso", "force": [true, 0, 0]}'),
        ("/api/forces", b'{"body": "torso", "force": [10, 0, 0], "duration": "1"}'),
        (
            "/api/end_effectors/move",
            b'{"end_effector": "right_hand", "target": [0, 0, 1], "duration": "2"}',
        ),
    ],
)
def test_numbers_must_be_json_numbers(fuzzer: Fuzzer, path: str, raw: bytes) -> None:
    """A string or a boolean where a number belongs is refused (422, naming the
    field), not converted: ``true`` had set the CoM stiffness to 1 N/m."""
    response = fuzzer.send("POST", path, content=raw)  # asserts: nothing changed
    assert response.status_code == 422, response.text
    assert "valid number" in response.json()["detail"]


def test_a_body_cut_short_runs_nothing(fuzzer: Fuzzer) -> None:
    """The client declares more bytes than it sends, then goes away: the first
    bytes are a valid body (``{}`` resumes the paused lab, a whole force is
    pushed), but a body that never finished is not a request."""
    port = fuzzer.lab.config.api_port
    before = fingerprint(fuzzer.sim)
    for path, body in (
        (b"/api/resume", b"{}"),
        (b"/api/forces", b'{"body": "right_hand", "force": [5, 0, 0]}'),
    ):
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(
                b"POST " + path + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Type: application/json\r\nX-Requested-With: test\r\n"
                b"Content-Length: " + str(len(body) + 40).encode() + b"\r\n\r\n" + body
            )
            sock.shutdown(socket.SHUT_WR)  # the rest never comes
            assert sock.recv(4096) == b""  # no answer: the connection closes
    assert fingerprint(fuzzer.sim) == before
    # the same bytes, whole, do run (the test can fail)
    assert fuzzer.client.post("/api/resume", json={}).status_code == 200
    assert fingerprint(fuzzer.sim) != before
    fuzzer.restore()


def test_unknown_routes_and_methods(fuzzer: Fuzzer) -> None:
    for method, path in [
        ("GET", "/api/nope"),
        ("POST", "/api/state"),
        ("PUT", "/api/reset"),
        ("GET", "/api/../../etc/passwd"),
        ("GET", "/web/../../etc/passwd"),
        ("GET", "/web/%2e%2e/%2e%2e/etc/passwd"),
    ]:
        response = fuzzer.send(method, path)
        assert response.status_code in (404, 405), (method, path)
        assert "root:" not in response.text
    assert fuzzer.sim.running
