"""A lab nobody watches does less (issue 12, point 1), tested from outside: a real
``python -m server`` process, read through its API, and raw viser websocket
clients coming and going.

With no viewer connected, the simulation process forwards (and builds) its state
at 20 Hz instead of 100 Hz and the 3-D view sends nothing (server/view/
scene_view.py, UNWATCHED_HZ); a viewer connecting brings both back at once.
``GET /api/state`` shows the rate: the simulated time it reports changes as often
as a new state arrives. A command's answer always carries the state it made.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import replace

import httpx
import pytest

from benchmarks.lab_process import LabProcess
from server.app.lab import LabConfig
from tests.conftest import RunningLab, free_port
from tests.view.raw_viewer import RawViewer

WINDOW = 2.0
"""Seconds of polling per measurement [s]."""


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess("--idle-suspend", "0") as process:
        yield process


def state_rate(client: httpx.Client, seconds: float = WINDOW) -> float:
    """New simulation states per second [Hz] seen by polling ``GET /api/state``
    as fast as the server answers (distinct simulated times)."""
    times = set()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        times.add(client.get("/api/state").json()["time"])
    return (len(times) - 1) / seconds


def pose_messages(viewer: RawViewer) -> int:
    return sum(
        m.get("type") in ("SetOrientationMessage", "SetPositionMessage")
        for m in list(viewer.messages)
    )


def test_state_rate_follows_the_viewers(lab: LabProcess) -> None:
    with httpx.Client(base_url=lab.api_url, timeout=10.0) as client:
        time.sleep(1.0)
        alone = state_rate(client)
        viewer = RawViewer(lab.viser_port)
        try:
            time.sleep(0.5)
            watched = state_rate(client)
            before = pose_messages(viewer)
            time.sleep(1.0)
            streamed = pose_messages(viewer) - before
        finally:
            viewer.close()
        time.sleep(1.5)  # the view notices the last viewer left within a frame
        left = state_rate(client)
    # 20 Hz alone, 100 Hz watched (the poller's own pace and a loaded machine
    # lower both; the margins keep them apart)
    assert 8.0 <= alone <= 30.0, alone
    assert watched >= 50.0, watched
    assert 8.0 <= left <= 30.0, left
    assert streamed > 0, "a connected viewer receives the robot's poses"


def test_a_command_answers_with_the_state_it_made(lab: LabProcess) -> None:
    """Alone, the forwarded state is up to 50 ms old, but a command's answer and
    the state read right after it are the ones the command made."""
    with httpx.Client(base_url=lab.api_url, timeout=10.0) as client:
        paused = client.post("/api/pause", json={}).json()
        try:
            after = client.get("/api/state").json()
            assert paused["status"] == after["status"] == "paused"
            assert after["time"] == paused["time"]
        finally:
            client.post("/api/resume", json={})
        resumed = client.get("/api/state").json()
        assert resumed["status"] == "standing"


def test_unwatched_in_process_lab_keeps_its_plots_and_publishes_less() -> None:
    """In one process: the loop publishes every 50 ms alone and every 5 ms with a
    viewer; the live plots keep their history meanwhile, so the first viewer sees
    the last seconds."""
    from server.sim.loop import PUBLISH_PERIOD, UNWATCHED_PUBLISH_PERIOD

    config = replace(
        LabConfig(), api_port=free_port(), viser_port=free_port(), sim_process=False
    )
    running = RunningLab(config)
    running.start()
    try:
        sim, view = running.lab.sim, running.lab.view
        time.sleep(1.5)
        assert view.watched is False
        assert sim.publish_period == UNWATCHED_PUBLISH_PERIOD  # type: ignore[attr-defined]
        series = view.plots._buffers["com"]
        samples = len(series.t)
        time.sleep(1.0)
        assert len(series.t) >= samples + 3, "the plots sample without viewers"
        viewer = RawViewer(config.viser_port)
        try:
            deadline = time.monotonic() + 5.0
            while view.watched is not True and time.monotonic() < deadline:
                time.sleep(0.05)
            assert view.watched is True
            assert sim.publish_period == PUBLISH_PERIOD  # type: ignore[attr-defined]
        finally:
            viewer.close()
    finally:
        running.stop()
