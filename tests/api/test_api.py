"""The JSON API against a real uvicorn server on free ports, real simulation."""

from __future__ import annotations

import re
import time

import httpx
import pytest

from tests.conftest import RunningLab


def get_state(lab: RunningLab) -> dict:
    response = httpx.get(f"{lab.api_url}/api/state", timeout=5.0)
    assert response.status_code == 200
    return response.json()


def test_health(running_lab: RunningLab) -> None:
    response = httpx.get(f"{running_lab.api_url}/api/health")
    assert response.status_code == 200 and response.json()["status"] == "ok"


def test_state_has_documented_fields(running_lab: RunningLab) -> None:
    state = get_state(running_lab)
    assert state["status"] in ("standing", "fallen", "paused")
    assert isinstance(state["time"], float) and state["time"] >= 0.0
    assert len(state["base"]["position"]) == 3
    quat = state["base"]["quaternion_wxyz"]
    assert len(quat) == 4 and sum(x * x for x in quat) == pytest.approx(1.0, abs=1e-6)
    assert len(state["com"]) == 3 and 0.7 < state["com"][2] < 1.0  # TALOS CoM ≈ 0.88 m
    assert "leg_left_4_joint" in state["joints"] and len(state["joints"]) == 32


def test_time_advances_in_real_time(running_lab: RunningLab) -> None:
    t0, w0 = get_state(running_lab)["time"], time.monotonic()
    time.sleep(1.0)
    t1, w1 = get_state(running_lab)["time"], time.monotonic()
    # Target factor 1.0: simulated time advances and never outruns the wall clock.
    # The lower bound is loose on purpose: on a loaded 2-core machine the 1 kHz loop
    # falls behind (measured throughput lives in benchmarks/, not in pass/fail tests).
    assert 0.2 < (t1 - t0) / (w1 - w0) < 1.3


def test_pause_resume_reset(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    paused = httpx.post(f"{api}/api/pause", json={}).json()
    assert paused["status"] == "paused"
    t_paused = paused["time"]
    time.sleep(0.3)
    assert get_state(running_lab)["time"] == t_paused
    resumed = httpx.post(f"{api}/api/resume", json={}).json()
    assert resumed["status"] == "standing"
    time.sleep(0.3)
    assert get_state(running_lab)["time"] > t_paused
    reset = httpx.post(f"{api}/api/reset", json={}).json()
    assert reset["time"] < 0.05 and reset["step"] <= 50


@pytest.mark.parametrize(
    ("path", "payload", "needle"),
    [
        ("/api/reset", {"hard": True}, "allowed fields"),
        ("/api/simulation", {"realtime_factor": -1}, "realtime_factor"),
        ("/api/simulation", {"realtime_factor": 1e9}, "realtime_factor"),
        ("/api/simulation", {"realtime_factor": "fast"}, "realtime_factor"),
        ("/api/simulation", {"speed": 2}, "allowed fields: realtime_factor"),
    ],
)
def test_bad_input_is_refused_and_changes_nothing(
    running_lab: RunningLab, path: str, payload: dict, needle: str
) -> None:
    before = get_state(running_lab)
    response = httpx.post(f"{running_lab.api_url}{path}", json=payload)
    assert response.status_code == 422
    assert needle in response.json()["detail"]
    after = get_state(running_lab)
    assert after["target_realtime_factor"] == before["target_realtime_factor"]
    assert after["time"] >= before["time"]  # not reset, still running


def test_nan_is_refused(running_lab: RunningLab) -> None:
    response = httpx.post(
        f"{running_lab.api_url}/api/simulation",
        content=b'{"realtime_factor": NaN}',
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 422
    assert get_state(running_lab)["target_realtime_factor"] == 1.0


def test_the_slowest_and_a_glacial_factor(running_lab: RunningLab) -> None:
    """A vanishing factor once made the loop sleep for an age (and die on the
    overflow): it is refused naming the range, and the slowest valid one keeps
    the loop alive and answering."""
    api = running_lab.api_url
    refused = httpx.post(f"{api}/api/simulation", json={"realtime_factor": 1e-300})
    assert refused.status_code == 422 and "[0.01, 100]" in refused.text
    schema = httpx.get(f"{api}/openapi.json").json()
    assert "[0.01, 100]" in str(schema["components"]["schemas"]["SimulationSettings"])
    try:
        slow = httpx.post(f"{api}/api/simulation", json={"realtime_factor": 0.01})
        assert slow.status_code == 200
        t0 = get_state(running_lab)["time"]
        time.sleep(1.5)
        # commands still run at once, the health check still answers, time moves
        assert httpx.get(f"{api}/api/health").status_code == 200
        paused = httpx.post(f"{api}/api/pause", json={}, timeout=2.0)
        assert paused.status_code == 200 and paused.json()["status"] == "paused"
        assert 0.0 < paused.json()["time"] - t0 < 0.1
    finally:
        httpx.post(f"{api}/api/resume", json={})
        httpx.post(f"{api}/api/simulation", json={"realtime_factor": 1.0})


def test_realtime_factor_can_change(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    assert (
        httpx.post(f"{api}/api/simulation", json={"realtime_factor": 0.5}).status_code
        == 200
    )
    assert get_state(running_lab)["target_realtime_factor"] == 0.5
    assert (
        httpx.post(f"{api}/api/simulation", json={"realtime_factor": 1.0}).status_code
        == 200
    )


def test_landing_page_and_docs(running_lab: RunningLab) -> None:
    page = httpx.get(f"{running_lab.api_url}/").text
    assert "Humanoid balance lab" in page and "/docs" in page
    assert f":{running_lab.config.viser_port}/" in page
    assert httpx.get(f"{running_lab.api_url}/docs").status_code == 200
    schema = httpx.get(f"{running_lab.api_url}/openapi.json").json()
    # the docs work offline: every asset they load is served here, none by a CDN
    assert httpx.get(f"{running_lab.api_url}/redoc").status_code == 404  # not served
    for docs in ("/docs",):
        html = httpx.get(f"{running_lab.api_url}{docs}").text
        assets = re.findall(r'(?:src|href)="([^"]+)"', html)
        assert assets and not [a for a in assets if "//" in a], (docs, assets)
        for asset in assets:
            got = httpx.get(f"{running_lab.api_url}{asset}")
            assert got.status_code == 200 and len(got.content) > 100, asset
    assert "/api/state" in schema["paths"] and "/api/reset" in schema["paths"]


def test_state_reports_the_controller(running_lab: RunningLab) -> None:
    ctrl = get_state(running_lab)["controller"]
    assert ctrl["mode"] in ("giwc", "com_compliance")
    assert ctrl["qp_status"] == "ok"
    assert ctrl["potential"] > 0 and ctrl["margin"] > 0
    assert 0 < ctrl["tick_us"] < 1e5


def test_controller_mode_and_gains(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    info = httpx.get(f"{api}/api/controller").json()
    assert set(info["modes"]) == {"giwc", "com_compliance"}
    assert "com_stiffness_xy" in info["gains"]
    reply = httpx.post(
        f"{api}/api/controller",
        json={"mode": "com_compliance", "gains": {"com_damping_xy": 650.0}},
    )
    assert reply.status_code == 200, reply.text
    assert reply.json()["mode"] == "com_compliance"
    assert reply.json()["gains"]["com_damping_xy"] == 650.0
    time.sleep(0.1)
    state = get_state(running_lab)
    assert state["controller"]["mode"] == "com_compliance"
    assert state["com_desired"] is not None and len(state["com_desired"]) == 3
    assert state["status"] == "standing"  # switched without a reset
    httpx.post(
        f"{api}/api/controller",
        json={"mode": "giwc", "gains": {"com_damping_xy": 600.0}},
    )


@pytest.mark.parametrize(
    ("payload", "needle"),
    [
        ({"mode": "magic"}, "mode"),
        ({"gains": {"warp": 1.0}}, "valid gains"),
        ({"gains": {"com_stiffness_xy": -5.0}}, "com_stiffness_xy"),
        ({"gains": {"com_stiffness_xy": 1e9}}, "com_stiffness_xy"),
    ],
)
def test_bad_controller_settings_change_nothing(
    running_lab: RunningLab, payload, needle
) -> None:
    api = running_lab.api_url
    before = httpx.get(f"{api}/api/controller").json()
    reply = httpx.post(f"{api}/api/controller", json=payload)
    assert reply.status_code == 422 and needle in reply.json()["detail"]
    assert httpx.get(f"{api}/api/controller").json() == before


def test_external_force_lifecycle(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    reply = httpx.post(
        f"{api}/api/forces", json={"body": "right_hand", "force": [20, 0, 0]}
    )
    assert reply.status_code == 200, reply.text
    forces = get_state(running_lab)["forces"]
    assert (
        len(forces) == 1
        and forces[0]["body"] == "right_hand"
        and forces[0]["force"] == [20, 0, 0]
    )
    reply = httpx.post(
        f"{api}/api/forces",
        json={
            "body": "torso",
            "force": [0, 30, 0],
            "point": [0, 0, 0.1],
            "duration": 0.2,
        },
    )
    assert reply.status_code == 200
    assert len(get_state(running_lab)["forces"]) == 2
    time.sleep(0.8)  # the 0.2 s push expires in simulated time
    assert [f["body"] for f in get_state(running_lab)["forces"]] == ["right_hand"]
    cleared = httpx.delete(f"{api}/api/forces", headers={"X-Requested-With": "test"})
    assert cleared.status_code == 200
    assert get_state(running_lab)["forces"] == []
    assert "left_hand" in httpx.get(f"{api}/api/bodies").json()["aliases"]


@pytest.mark.parametrize(
    ("payload", "needle"),
    [
        ({"body": "tail", "force": [1, 0, 0]}, "valid"),
        ({"body": "torso", "force": [1, 0]}, "force"),
        ({"body": "torso", "force": [5000, 0, 0]}, "limit"),
        ({"body": "torso", "force": [1, 0, 0], "duration": -1}, "duration"),
        ({"body": "torso", "force": [1, 0, 0], "point": [0, 0, 9]}, "point"),
        ({"body": "torso", "force": [1, 0, 0], "color": "red"}, "allowed fields"),
    ],
)
def test_bad_forces_are_refused(running_lab: RunningLab, payload, needle) -> None:
    api = running_lab.api_url
    before = get_state(running_lab)["forces"]
    reply = httpx.post(f"{api}/api/forces", json=payload)
    assert reply.status_code == 422, reply.text
    assert needle in reply.json()["detail"]
    assert get_state(running_lab)["forces"] == before


def test_nan_force_is_refused(running_lab: RunningLab) -> None:
    reply = httpx.post(
        f"{running_lab.api_url}/api/forces",
        content=b'{"body": "torso", "force": [NaN, 0, 0]}',
        headers={"content-type": "application/json"},
    )
    assert reply.status_code == 422
    assert get_state(running_lab)["forces"] == []


def test_analysis_route_is_served(running_lab: RunningLab) -> None:
    """The GIWC analysis endpoint is part of the running app (tested in depth in
    tests/test_analysis_api.py): two feet, the CoM above their centre, feasible."""
    foot = {
        "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "half_extents": [0.105, 0.065],
        "friction": 0.7,
        "min_normal_force": 50.0,
        "max_normal_force": None,
    }
    body = {
        "contacts": [
            {"name": "left", "position": [0, 0.085, 0], **foot},
            {"name": "right", "position": [0, -0.085, 0], **foot},
        ],
        "mass": 90.0,
        "com": [0.0, 0.0, 0.88],
        "interaction_wrenches": [],
    }
    reply = httpx.post(  # its worker process may still be importing: time
        f"{running_lab.api_url}/api/analysis/equilibrium", json=body, timeout=60
    )
    assert reply.status_code == 200, reply.text
    data = reply.json()
    assert data["feasible"] is True and data["margin"] > 0
    assert (
        abs(data["optimal_com_xy"][0]) < 1e-6 and abs(data["optimal_com_xy"][1]) < 1e-6
    )


def test_contacts_and_refused_switch(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    state = httpx.get(f"{api}/api/contacts", timeout=30).json()
    assert state["in_contact"] == ["left_foot", "right_foot"]
    assert state["active"] == ["left_foot", "right_foot"]
    assert any(c["configuration"] == ["left_foot"] for c in state["configurations"])
    reply = httpx.post(
        f"{api}/api/contacts/switch",
        json={"configuration": ["left_foot", "right_hand"]},
    )
    assert reply.status_code == 422 and "Not in contact" in reply.json()["detail"]
    reply = httpx.post(
        f"{api}/api/contacts/switch", json={"configuration": ["left_knee"]}
    )
    assert reply.status_code == 422 and "valid" in reply.json()["detail"]
    assert httpx.get(f"{api}/api/contacts", timeout=30).json()["switch"] is None


@pytest.mark.parametrize("name", ["../standing", "/etc/passwd", "moonwalk"])
def test_scenario_names_that_look_like_paths_are_refused(
    running_lab: RunningLab, name
) -> None:
    before = get_state(running_lab)
    reply = httpx.post(f"{running_lab.api_url}/api/scenario", json={"name": name})
    assert reply.status_code == 422 and "available" in reply.json()["detail"]
    assert get_state(running_lab)["scenario"] == before["scenario"]


def test_scenario_list_and_load(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    listing = httpx.get(f"{api}/api/scenarios").json()
    names = [s["name"] for s in listing["scenarios"]]
    assert "standing" in names and "contact_switching" in names
    reply = httpx.post(
        f"{api}/api/scenario", json={"name": "contact_switching"}, timeout=60
    )
    assert reply.status_code == 200, reply.text
    assert reply.json()["scenario"] == "contact_switching"
    assert get_state(running_lab)["time"] < 1.0
    reply = httpx.post(f"{api}/api/scenario", json={"name": "standing"}, timeout=60)
    assert reply.status_code == 200
