"""A shift-drag push ends with the drag, even when the simulation is busy.

From outside: a real lab process, a raw websocket viewer that grabs a link with
Shift (viser's drag messages, as a browser sends them) and lets go while 24 API
callers fill the command pipe to the simulation (its process frozen a few
seconds), so that the first clear of the drag force is refused ("busy"). The
force must still be gone soon after.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from benchmarks.lab_process import LabProcess, process_tree
from tests.view.raw_viewer import RawViewer


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess() as lab:
        yield lab


def drag_forces(lab: LabProcess) -> list[dict]:
    forces = httpx.get(f"{lab.api_url}/api/forces", timeout=10).json()["forces"]
    return [f for f in forces if f.get("source") == "drag"]


def refusals(lab: LabProcess) -> int:
    """How often the server logged a refused release (the clear of the push)."""
    return sum(
        "Drag push refused" in line and "ClearForces" in line
        for line in lab.log().splitlines()
    )


def simulation_child(lab: LabProcess) -> int:
    """The pid of the lab's simulation child (its process is named so)."""
    for pid in process_tree(lab.pid)[1:]:
        if Path(f"/proc/{pid}/comm").read_text().strip() == "lab-simulation":
            return pid
    raise AssertionError("the lab has no simulation child")


def test_a_push_released_while_the_simulation_is_busy_still_ends(
    lab: LabProcess,
) -> None:
    viewer = RawViewer(lab.viser_port)
    try:
        bindings = [
            m
            for m in viewer.snapshot()
            if m.get("type") == "SetSceneNodeDragBindingsMessage" and m.get("bindings")
        ]
        assert bindings, "no draggable link in the scene"
        name = bindings[0]["name"]
        owner = bindings[0].get("owner", "")
        com = httpx.get(f"{lab.api_url}/api/state", timeout=10).json()["com"]
        target = [com[0] + 0.3, com[1], com[2]]

        def drag(phase: str, end: list[float]) -> None:
            viewer.send_raw(
                {
                    "type": "SceneNodeDragMessage",
                    "phase": phase,
                    "name": name,
                    "instance_index": None,
                    "start_position": com,
                    "start_screen_pos": [0, 0],
                    "end_position": end,
                    "end_screen_pos": [0, 0],
                    "button": "left",
                    "modifier": "shift",
                    "owner": owner,
                }
            )

        drag("start", com)
        time.sleep(0.3)
        drag("update", target)
        deadline = time.monotonic() + 10
        while not drag_forces(lab) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert drag_forces(lab), "the drag did not push"
        log_before = refusals(lab)
        stop = threading.Event()

        def flood() -> None:
            with httpx.Client(timeout=20) as client:
                while not stop.is_set():
                    try:
                        client.post(
                            f"{lab.api_url}/api/forces",
                            json={
                                "body": "pelvis",
                                "force": [1, 0, 0],
                                "duration": 0.01,
                            },
                        )
                    except httpx.HTTPError:
                        pass

        # The simulation child is frozen (as a starved process on a loaded
        # machine would be) while the callers keep its command pipe full: the
        # release then meets a full pipe on any machine, however fast. If the
        # push worker itself was waiting on the frozen child when the drag
        # ended, it sees the release once that push times out (6 s); the
        # freeze stays below the watchdog's silence limit (10 s).
        child = simulation_child(lab)
        os.kill(child, signal.SIGSTOP)
        try:
            callers = [threading.Thread(target=flood) for _ in range(24)]
            for caller in callers:
                caller.start()
            time.sleep(0.5)
            drag("end", target)
            deadline = time.monotonic() + 8.0
            while refusals(lab) == log_before and time.monotonic() < deadline:
                time.sleep(0.1)
        finally:
            os.kill(child, signal.SIGCONT)
        stop.set()
        for caller in callers:
            caller.join()
        assert refusals(lab) > log_before, "the release never met a full pipe"
        # the push ends with the drag, after retries once the pipe has room again
        deadline = time.monotonic() + 5
        while drag_forces(lab) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert drag_forces(lab) == [], "the drag force outlived the drag"
        assert simulation_child(lab) == child, "the watchdog replaced the child"
    finally:
        viewer.close()
