"""TALOS stands under the first controller, in real MuJoCo physics.

Oracles: the start pose (height, upright), and statics — the measured ground
wrenches on the feet carry the robot's whole weight m·g.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.robot.model_loading import RobotModels
from server.sim.loop import Simulation

HEIGHT_TOLERANCE = 0.02  # [m] the bound on base height drift
TILT_TOLERANCE_DEG = 2.0  # [deg] the bound on base tilt
WEIGHT_TOLERANCE = 0.02  # share of m·g; contact settling leaves < 1 %


def tilt_deg(quat_wxyz: np.ndarray) -> float:
    cos_tilt = 1.0 - 2.0 * (quat_wxyz[1] ** 2 + quat_wxyz[2] ** 2)
    return math.degrees(math.acos(min(1.0, cos_tilt)))


@pytest.fixture(scope="module")
def stood_10s(models: RobotModels) -> tuple[Simulation, list]:
    sim = Simulation(models, realtime_factor=0.0)
    start = sim.snapshot
    trace = []
    for _ in range(100):  # 10 s in 0.1 s chunks
        sim.step(100)
        trace.append(sim.snapshot)
    return sim, [start, *trace]


def test_stands_10_seconds(stood_10s) -> None:
    _, trace = stood_10s
    z0 = trace[0].base_position[2]
    assert trace[-1].time == pytest.approx(10.0)
    for snap in trace:
        assert snap.status == "standing"
        assert abs(snap.base_position[2] - z0) < HEIGHT_TOLERANCE
        assert tilt_deg(snap.base_quat_wxyz) < TILT_TOLERANCE_DEG


def test_feet_carry_the_weight(stood_10s, models: RobotModels) -> None:
    sim, trace = stood_10s
    total = sum(w[:3] for w in trace[-1].foot_wrenches.values())
    weight = sim.dynamics.mass * -sim.model.opt.gravity[2]
    assert total[2] == pytest.approx(weight, rel=WEIGHT_TOLERANCE)
    assert (
        abs(total[0]) < WEIGHT_TOLERANCE * weight
        and abs(total[1]) < WEIGHT_TOLERANCE * weight
    )


def test_fall_is_detected(models: RobotModels) -> None:
    """Without torques the robot collapses, and the status says so with a reason."""
    sim = Simulation(models, realtime_factor=0.0)
    sim.balance_controller.compute = lambda q, v: np.zeros(sim.map.n_joints)  # limp
    sim.step(3000)
    snap = sim.snapshot
    assert snap.status == "fallen"
    assert snap.fall_reason and (
        "height" in snap.fall_reason or "tilt" in snap.fall_reason
    )
    sim.reset()
    assert sim.snapshot.status == "standing" and sim.snapshot.time == 0.0


def test_the_checks_run_at_their_rates(models: RobotModels) -> None:
    """Fall checks every FALL_CHECK_PERIOD ticks, health checks every
    CHECK_PERIOD (nested in the fall checks, so its period must be a multiple),
    counted over one simulated second."""
    from server.sim.balance_health import CHECK_PERIOD
    from server.sim.loop import FALL_CHECK_PERIOD

    sim = Simulation(models, realtime_factor=0.0)
    calls = {"fall": 0, "health": 0}
    check_fall, check_health = sim._check_fall, sim._check_health

    def counted_fall() -> bool:
        calls["fall"] += 1
        return check_fall()

    def counted_health() -> None:
        calls["health"] += 1
        check_health()

    sim._check_fall, sim._check_health = counted_fall, counted_health  # type: ignore[method-assign]
    ticks = 1000
    sim.step(ticks)
    assert calls["fall"] == ticks // FALL_CHECK_PERIOD
    assert calls["health"] == ticks // CHECK_PERIOD
    assert sim.snapshot.health.margin_measured is not None  # the checks ran for real
