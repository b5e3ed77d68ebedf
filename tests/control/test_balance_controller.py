"""The paper's controller in real MuJoCo: standing, pulls, pushes, limits, fallback.

Oracles: static equilibrium (a forward force F at height h must move the CoM back by
F·h/(m g) for the ZMP to stay centred), the start pose, and comparisons between the
two controller modes at the same CoM stiffness (the paper's claim).
"""

from __future__ import annotations

import numpy as np
import pytest

from server.robot.model_loading import RobotModels
from tests.sim_helpers import (
    HANDS,
    holds_hand_force,
    new_sim,
    ramp_hand_force,
    tilt_deg,
)

TILT_LIMIT_DEG = 2.0  # the bound while standing
COM_DRIFT_LIMIT = 0.01  # [m] the bound while standing
SHIFT_TOLERANCE = 0.25  # the issue's ±25 % on F·h/(m g)
BISECTION_RESOLUTION = 20.0  # [N]


@pytest.mark.parametrize("mode", ["giwc", "com_compliance"])
def test_stands_30_seconds(models: RobotModels, mode: str) -> None:
    sim = new_sim(models, mode)
    sim.step(200)
    com0 = sim.snapshot.com.copy()
    for _ in range(60):
        sim.step(500)
        snap = sim.snapshot
        assert snap.status == "standing"
        assert tilt_deg(snap.base_quat_wxyz) < TILT_LIMIT_DEG
        assert np.linalg.norm(snap.com[:2] - com0[:2]) < COM_DRIFT_LIMIT
        assert snap.controller.qp_status == "ok"
    assert snap.time == pytest.approx(30.2)


# The pull is the 100 N; the push is smaller: pushed back, TALOS's elbows and
# wrists (17.9 and 6.6 N·m) saturate near 45 N per hand in this arm posture.
@pytest.mark.parametrize("force_x", [100.0, -60.0])
def test_steady_hand_force_shifts_com_by_statics(
    models: RobotModels, force_x: float
) -> None:
    """A forward pull moves the CoM back by F·h/(m g); a push moves it forward."""
    sim = new_sim(models, "giwc")
    sim.step(300)
    com0 = sim.snapshot.com.copy()
    height = np.mean([sim.dynamics.frame_position(h)[2] for h in HANDS])
    ramp_hand_force(sim, force_x)
    sim.step(6000)
    snap = sim.snapshot
    assert snap.status == "standing"
    weight = sim.dynamics.mass * sim.dynamics.gravity_acceleration
    expected = -force_x * height / weight
    shift = snap.com[0] - com0[0]
    print(
        f"F = {force_x:+.0f} N at h = {height:.3f} m: "
        f"CoM shift {shift:+.4f} m, statics {expected:+.4f} m"
    )
    assert shift == pytest.approx(expected, rel=SHIFT_TOLERANCE)
    assert snap.controller.qp_status == "ok"


@pytest.mark.parametrize("mode", ["giwc", "com_compliance"])
def test_recovers_from_torso_push(models: RobotModels, mode: str) -> None:
    sim = new_sim(models, mode)
    sim.step(300)
    sim.add_force("torso", [300.0, 0.0, 0.0], duration=0.1)
    peak = 0.0
    for _ in range(30):
        sim.step(100)
        peak = max(peak, tilt_deg(sim.snapshot.base_quat_wxyz))
        assert sim.snapshot.status == "standing"
    snap = sim.snapshot
    assert not snap.forces  # the push expired
    assert tilt_deg(snap.base_quat_wxyz) < TILT_LIMIT_DEG
    assert np.linalg.norm(snap.com_velocity) < 0.02
    print(f"{mode}: peak tilt {peak:.1f} deg")


def largest_held_force(
    models: RobotModels, mode: str, low: float, high: float
) -> float:
    """Bisection on the steady forward hand force held for 10 s [N]."""
    assert holds_hand_force(models, mode, low)
    while high - low > BISECTION_RESOLUTION:
        mid = 0.5 * (low + high)
        if holds_hand_force(models, mode, mid):
            low = mid
        else:
            high = mid
    return low


@pytest.mark.slow
def test_giwc_holds_clearly_more_than_com_compliance(models: RobotModels) -> None:
    """The paper's point, at the same CoM stiffness K_xy."""
    held = {
        mode: largest_held_force(models, mode, 40.0, 360.0)
        for mode in ("giwc", "com_compliance")
    }
    print(f"largest steady hand force held 10 s: {held}")
    assert held["giwc"] >= 1.3 * held["com_compliance"]


def test_infeasible_pull_reports_fallback_and_keeps_running(
    models: RobotModels,
) -> None:
    sim = new_sim(models, "giwc")
    sim.step(200)
    for hand in HANDS:
        sim.add_force(hand, [1000.0, 0.0, 0.0])
    statuses = set()
    for _ in range(20):
        sim.step(50)
        statuses.add(sim.snapshot.controller.qp_status)
    snap = sim.snapshot
    assert "relaxed" in statuses
    assert snap.controller.slack_norm > 0 or snap.controller.qp_status == "relaxed"
    assert np.all(np.isfinite(snap.body_xpos))
    assert snap.time == pytest.approx(1.2)


def test_mode_switch_without_reset(models: RobotModels) -> None:
    sim = new_sim(models, "giwc")
    sim.step(500)
    t = sim.snapshot.time
    sim.balance_controller.set_mode("com_compliance")
    sim.step(500)
    snap = sim.snapshot
    assert snap.controller.mode == "com_compliance" and snap.time > t
    assert snap.controller.com_desired is not None
    assert snap.status == "standing"
