"""Idle labs cost nothing (issue 12, point 2), tested from outside: a real
``python -m server`` process with a short ``--idle-suspend``, read through its API
and a raw viser websocket client.

Health does not count as use (it never wakes the lab), so the tests watch the
suspension through ``GET /api/health``; every other request and every viewer
wakes it. CPU is read from /proc for the simulation process and the server
separately, with generous margins (the machine is shared): the CPU figures a
teacher plans with come from ``python -m benchmarks bench_idle``, not from here.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from benchmarks.lab_process import LabProcess, cpu_seconds, process_tree
from tests.view.raw_viewer import RawViewer

IDLE = 2.0
"""The lab's --idle-suspend [s]."""
ROOT = Path(__file__).resolve().parents[2]


def simulation_pid(lab: LabProcess) -> int:
    """The lab's simulation process (its ``comm`` is lab-simulation)."""
    for pid in process_tree(lab.pid)[1:]:
        try:
            if Path(f"/proc/{pid}/comm").read_text().strip() == "lab-simulation":
                return pid
        except OSError:
            pass
    raise AssertionError("no simulation process found")


def health(lab: LabProcess) -> dict:
    response = httpx.get(f"{lab.api_url}/api/health", timeout=10.0)
    assert response.status_code == 200, response.text
    return response.json()


def wait_suspended(lab: LabProcess, timeout: float = 30.0) -> dict:
    """Poll health (which does not wake the lab) until the lab says it sleeps."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        answer = health(lab)
        if answer["suspended"]:
            return answer
        time.sleep(0.2)
    raise AssertionError(f"not suspended within {timeout} s: {health(lab)}")


def wait_awake(lab: LabProcess, timeout: float) -> float:
    """Seconds until health says the lab runs again."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if not health(lab)["suspended"]:
            return time.monotonic() - start
        time.sleep(0.05)
    raise AssertionError(f"still suspended after {timeout} s")


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess("--idle-suspend", str(IDLE)) as running:
        yield running


def test_suspends_stops_time_and_cpu_and_health_does_not_wake(lab: LabProcess):
    answer = wait_suspended(lab)
    assert answer["status"] == "ok"  # a proxy's health check still passes
    assert "no viewer and no API request" in answer["suspended_reason"]
    assert answer["idle"]["idle_suspend_after"] == IDLE
    child, parent = simulation_pid(lab), lab.pid
    t0 = answer["time"]
    cpu0 = cpu_seconds(child), cpu_seconds(parent)
    wall0 = time.monotonic()
    for _ in range(6):  # health every 0.5 s must not wake it
        time.sleep(0.5)
        answer = health(lab)
        assert answer["suspended"], answer
        assert answer["time"] == t0  # simulated time stands still
    wall = time.monotonic() - wall0
    child_cores = (cpu_seconds(child) - cpu0[0]) / wall
    parent_cores = (cpu_seconds(parent) - cpu0[1]) / wall
    # a running lab's child uses ~0.3-0.5 core at real time; asleep it is ~0
    assert child_cores < 0.2, f"simulation process used {child_cores:.2f} core"
    assert parent_cores < 0.3, f"server used {parent_cores:.2f} core"


def test_read_only_request_resumes_in_the_same_state(lab: LabProcess):
    asleep = wait_suspended(lab)
    started = time.monotonic()
    state = httpx.get(f"{lab.api_url}/api/state", timeout=10.0).json()
    assert time.monotonic() - started < 3.0  # the answer does not wait for a wake
    assert state["suspended"] is False
    wake = state["idle"]["last_wake"]
    assert wake["by"] == "GET /api/state"
    assert wake["slept_seconds"] > 0
    # it goes on from the suspended instant, not from zero and not caught up
    assert asleep["time"] <= state["time"] < asleep["time"] + 0.5
    assert state["status"] == "standing"
    later = health(lab)
    assert not later["suspended"]
    time.sleep(1.0)
    assert health(lab)["time"] > later["time"]  # simulated time moves again


def test_paused_lab_suspends_and_resumes_exactly_as_it_was(lab: LabProcess):
    api = lab.api_url
    headers = {"X-Requested-With": "test"}
    force = {"body": "torso", "force": [0.0, 25.0, 0.0], "duration": 500.0}
    assert httpx.post(f"{api}/api/forces", json=force, timeout=10).status_code == 200
    time.sleep(0.5)
    paused = httpx.post(f"{api}/api/pause", headers=headers, timeout=10).json()
    before = httpx.get(f"{api}/api/state", timeout=10).json()
    wait_suspended(lab)
    after = httpx.get(f"{api}/api/state", timeout=10).json()
    assert not after["suspended"] and after["idle"]["last_wake"]["slept_seconds"] > 0
    assert after["status"] == before["status"] == paused["status"] == "paused"
    assert after["time"] == before["time"]
    assert after["base"] == before["base"]
    assert after["joints"] == before["joints"]
    assert after["forces"] == before["forces"] and len(after["forces"]) == 1
    assert after["scenario"] == before["scenario"]
    assert httpx.post(f"{api}/api/resume", headers=headers, timeout=10).is_success
    assert httpx.delete(f"{api}/api/forces", headers=headers, timeout=10).is_success


def test_a_viewer_resumes_it_keeps_it_awake_and_is_told(lab: LabProcess):
    wait_suspended(lab)
    viewer = RawViewer(lab.viser_port)
    try:
        assert wait_awake(lab, timeout=5.0) < 5.0
        # the status panel says, in student words, that the lab slept
        viewer.wait_for(
            lambda m: "slept for" in str(m.get("updates", {}).get("content", "")),
            timeout=15.0,
        )
        start = health(lab)["time"]
        end = time.monotonic() + 3 * IDLE
        while time.monotonic() < end:  # a connected viewer keeps it awake
            answer = health(lab)
            assert not answer["suspended"], answer
            time.sleep(0.3)
        assert health(lab)["time"] > start + IDLE  # and it runs meanwhile
    finally:
        viewer.close()
    wait_suspended(lab)  # gone, the lab sleeps again


def test_idle_suspend_out_of_range_is_refused():
    bad_values = ("-1", "0.5", "nan", "100000")
    runs = [  # side by side: each start pays Python's imports
        subprocess.Popen(
            [sys.executable, "-m", "server", "--idle-suspend", bad],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for bad in bad_values
    ]
    for bad, run in zip(bad_values, runs, strict=True):
        _, stderr = run.communicate(timeout=60)
        assert run.returncode == 2, (bad, stderr[-500:])
        assert "0 (never) or a delay in [1, 86400] s" in stderr


def test_in_process_simulation_suspends_and_resumes_too():
    """--in-process: the loop in the server's own process suspends the same way."""
    with LabProcess("--in-process", "--idle-suspend", str(IDLE)) as lab:
        asleep = wait_suspended(lab)
        time.sleep(1.0)
        assert health(lab)["time"] == asleep["time"]
        state = httpx.get(f"{lab.api_url}/api/state", timeout=10.0).json()
        assert not state["suspended"]
        assert asleep["time"] <= state["time"] < asleep["time"] + 0.5
        later = health(lab)["time"]
        time.sleep(1.0)
        assert health(lab)["time"] > later
