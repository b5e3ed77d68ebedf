"""The JSON API against a real uvicorn server on free ports, real simulation."""

from __future__ import annotations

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
    assert response.status_code == 200 and response.json() == {"status": "ok"}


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
    # target factor 1.0: simulated time tracks the wall clock (loose: a shared CI core)
    assert 0.5 < (t1 - t0) / (w1 - w0) < 1.3


def test_pause_resume_reset(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    paused = httpx.post(f"{api}/api/pause").json()
    assert paused["status"] == "paused"
    t_paused = paused["time"]
    time.sleep(0.3)
    assert get_state(running_lab)["time"] == t_paused
    resumed = httpx.post(f"{api}/api/resume").json()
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
    assert "/api/state" in schema["paths"] and "/api/reset" in schema["paths"]
