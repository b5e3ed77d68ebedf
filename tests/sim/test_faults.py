"""Faults are survived, visibly: each one injected into a real Simulation.

Injected with real components only: a real push knocks the robot over, NaN is
written into the real MjData (MuJoCo then raises its own warning), the real
controller instance gets a ``compute`` that raises or returns NaN. The QP fallback
(``qp_status`` ``relaxed``) is covered by tests/test_balance_controller.py. An
overlay that raises is injected into the streaming thread of a real lab.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from server.api.state_json import snapshot_json
from server.app.lab import BalanceLab, LabConfig
from server.core.errors import CommandError
from server.robot.model_loading import RobotModels
from server.sim.loop import Simulation
from tests.conftest import free_port
from tests.sim_helpers import wait_until as wait_for
from tests.view.raw_viewer import RawViewer

PUSH = [0.0, 2500.0, 0.0]
"""A sideways shove at the torso that no controller recovers from [N]."""


def knock_over(sim: Simulation, max_steps: int = 4000) -> None:
    """Push sideways at the torso until the fall detector fires."""
    sim.add_force("torso", PUSH, duration=0.3)
    for _ in range(max_steps // 50):
        sim.step(50)
        if sim.snapshot.status == "fallen":
            return
    raise AssertionError(f"robot did not fall: {sim.snapshot.status}")


@pytest.fixture
def running_sim(models: RobotModels) -> Iterator[Simulation]:
    """A real simulation thread at real time (stopped after the test)."""
    sim = Simulation(models, realtime_factor=1.0)
    sim.start()
    yield sim
    sim.stop()


def test_fall_is_reported_and_reset_stands_again(models: RobotModels) -> None:
    sim = Simulation(models, realtime_factor=0.0)
    sim.step(100)
    knock_over(sim)
    snap = sim.snapshot
    assert snap.status == "fallen" and snap.fall_reason
    assert snap.last_fault is not None and snap.last_fault.kind == "fall"
    assert snap.auto_reset is None
    sim.step(2000)  # no auto-reset by default: it stays fallen
    assert sim.snapshot.status == "fallen"
    sim.reset()
    snap = sim.snapshot
    assert snap.status == "standing" and snap.time == 0.0 and snap.fall_reason is None
    assert snap.last_fault.kind == "fall"  # why it was reset stays visible


def test_auto_reset_after_the_configured_delay(models: RobotModels) -> None:
    delay = 0.5
    sim = Simulation(models, realtime_factor=0.0, auto_reset=delay)
    sim.step(100)
    knock_over(sim)
    fallen_at = sim.snapshot.time
    sim.step(int(0.8 * delay / sim.dt))
    assert sim.snapshot.status == "fallen", "reset before the delay"
    sim.step(int(0.4 * delay / sim.dt))
    snap = sim.snapshot
    assert snap.status == "standing", (fallen_at, snap.time)
    assert snap.time < 0.4 * delay  # reset once, at fall + delay
    assert snap.fall_reason is None and snap.faults["fall"] == 1
    assert snapshot_json(snap)["auto_reset"] == delay


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_auto_reset_delay_is_validated(models: RobotModels, value: float) -> None:
    with pytest.raises(CommandError, match="auto_reset"):
        Simulation(models, auto_reset=value)


@pytest.mark.parametrize("field", ["qvel", "qpos"])
def test_nan_state_resets_instead_of_streaming_garbage(
    running_sim: Simulation, field: str
) -> None:
    sim = running_sim
    assert wait_for(lambda: sim.snapshot.time > 0.3)

    def poison(s: Simulation) -> None:
        getattr(s.data, field)[s.map.root_qadr + 2 if field == "qpos" else 0] = np.nan

    sim.submit(poison)
    # the controller may see the NaN state first (a controller fault in the same
    # tick); the physics check then resets
    assert wait_for(
        lambda: (f := sim.snapshot.last_fault) is not None and f.kind == "physics"
    )
    fault = sim.snapshot.last_fault
    assert ("BADQVEL" if field == "qvel" else "BADQPOS") in fault.message
    # reset to the start pose (not MuJoCo's own reset to the model's zero pose)
    assert wait_for(lambda: sim.snapshot.time > 0.2)
    snap = sim.snapshot
    assert sim.running and snap.status == "standing"
    assert snap.time < fault.time + 0.5
    assert snap.base_position[2] > 0.9  # half-sitting pelvis height, not qpos0 = 0
    for array in (snap.body_xpos, snap.joint_angles, snap.joint_torques, snap.com):
        assert np.all(np.isfinite(array))


def test_controller_exception_keeps_the_loop_alive(running_sim: Simulation) -> None:
    sim = running_sim
    ctrl = sim.balance_controller
    assert wait_for(lambda: sim.snapshot.time > 0.3)
    calls = {"n": 0}

    def broken(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        raise RuntimeError("injected controller failure")

    ctrl.compute = broken  # type: ignore[method-assign]
    try:
        assert wait_for(lambda: sim.snapshot.status == "fault")
        t0 = sim.snapshot.time
        assert wait_for(lambda: sim.snapshot.time > t0 + 0.2)  # time goes on
        snap = sim.snapshot
        assert sim.running and calls["n"] > 100
        assert "injected controller failure" in snap.controller_fault
        assert snap.last_fault.kind == "controller"
        assert snap.faults["controller"] == 1  # one fault, however many ticks
        limits = sim.effort_limits
        assert np.all(np.isfinite(snap.joint_torques))
        assert np.all(np.abs(snap.joint_torques) <= limits + 1e-9)
        assert np.any(snap.joint_torques != 0.0)  # last good torques, not limp
    finally:
        del ctrl.compute  # the class's method again
    assert wait_for(lambda: sim.snapshot.status != "fault")
    assert sim.snapshot.controller_fault is None


def test_non_finite_torques_count_as_a_controller_fault(
    running_sim: Simulation,
) -> None:
    sim = running_sim
    ctrl = sim.balance_controller
    good = ctrl.compute

    def nan_torques(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        tau = good(q, v).copy()
        tau[3] = np.nan
        return tau

    ctrl.compute = nan_torques  # type: ignore[method-assign]
    try:
        assert wait_for(lambda: sim.snapshot.status == "fault")
        assert "non-finite torques" in sim.snapshot.controller_fault
        assert np.all(np.isfinite(sim.snapshot.joint_torques))
    finally:
        del ctrl.compute
    assert wait_for(lambda: sim.snapshot.status == "standing")


def test_failure_inside_the_balance_controller_says_so(
    running_sim: Simulation,
) -> None:
    """The controller's own guard: damping torques and ``qp_status`` ``error``."""
    sim = running_sim
    ctrl = sim.balance_controller

    def broken(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        raise np.linalg.LinAlgError("injected singular matrix")

    ctrl.dyn.update = broken  # type: ignore[method-assign]  # its first step
    try:
        assert wait_for(lambda: sim.snapshot.controller.qp_status == "error")
        t0 = sim.snapshot.time
        assert wait_for(lambda: sim.snapshot.time > t0 + 0.1) and sim.running
    finally:
        del ctrl.dyn.update
    assert wait_for(lambda: sim.snapshot.controller.qp_status == "ok")


def test_any_loop_exception_is_survived(running_sim: Simulation) -> None:
    """An error outside the controller (here: in the fall check) resets, logged."""
    sim = running_sim

    def broken() -> None:
        raise ValueError("injected loop failure")

    sim.monitor.check_fall = broken  # type: ignore[method-assign]
    try:
        assert wait_for(
            lambda: getattr(sim.snapshot.last_fault, "kind", None) == "loop"
        )
        assert "injected loop failure" in sim.snapshot.last_fault.message
    finally:
        del sim.monitor.check_fall
    assert sim.running
    t0 = sim.snapshot.time
    assert wait_for(lambda: sim.snapshot.time > t0 + 0.2)
    assert sim.snapshot.status == "standing"


def test_overlay_exception_never_stops_the_simulation_or_the_stream() -> None:
    """A failing overlay inside the real viser streaming thread of a real lab,
    watched by a raw websocket viewer (a lab nobody watches streams nothing)."""
    config = replace(LabConfig(), api_port=free_port(), viser_port=free_port())
    lab = BalanceLab(config)
    lab.start()
    viewer = RawViewer(config.viser_port)
    overlays = lab.view.overlays
    calls = {"n": 0}

    def broken(frame: object) -> None:
        calls["n"] += 1
        raise RuntimeError("injected overlay failure")

    try:
        assert wait_for(lambda: lab.view.frames_sent > 0, timeout=30.0)
        overlays.update = broken  # type: ignore[method-assign]
        assert wait_for(lambda: calls["n"] >= 3)
        t0, frames0 = lab.sim.snapshot.time, lab.view.frames_sent
        assert wait_for(lambda: lab.sim.snapshot.time > t0 + 0.3)
        assert lab.sim.running and lab.view.streaming
        assert calls["n"] >= 5  # retried each frame
        assert lab.sim.snapshot.status == "standing"
        del overlays.update
        assert wait_for(lambda: lab.view.frames_sent > frames0 + 3)
    finally:
        viewer.close()
        lab.stop()
