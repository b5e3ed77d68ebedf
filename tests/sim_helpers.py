"""Helpers for the simulation tests: ramped forces, tilt, quick headless runs."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from server.robot.model_loading import RobotModels, load_models
from server.scenarios.loading import load_scenario
from server.sim.loop import Simulation

HANDS = ("left_hand", "right_hand")


def wait_until(predicate: Callable[[], object], timeout: float = 10.0) -> bool:
    """Poll ``predicate`` every 20 ms; True as soon as it holds, False at timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def process_alive(pid: int | None) -> bool:
    """Is process ``pid`` running (a zombie counts as exited)? Linux /proc."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def tilt_deg(quat_wxyz: np.ndarray) -> float:
    """Angle between the base's z axis and the world's [deg]."""
    cos_tilt = 1.0 - 2.0 * (quat_wxyz[1] ** 2 + quat_wxyz[2] ** 2)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))


def new_sim(models: RobotModels, mode: str = "giwc") -> Simulation:
    sim = Simulation(models, realtime_factor=0.0)
    sim.balance_controller.set_mode(mode)
    return sim


def ramp_hand_force(sim: Simulation, total_force_x: float, ramp_s: float = 1.0) -> None:
    """Ramp a horizontal force, shared by both hands, from 0 to total_force_x [N]."""
    steps = max(1, int(ramp_s / 0.01))
    for k in range(1, steps + 1):
        for hand in HANDS:
            sim.add_force(
                hand,
                [0.5 * total_force_x * k / steps, 0.0, 0.0],
                point=[0.0, 0.0, -0.05],  # at the hand frame (models/talos.toml)
                source=hand,
                replaces=(hand,),
            )
        sim.step(10)


def holds_hand_force(
    models: RobotModels, mode: str, force_x: float, hold_s: float = 10.0
) -> bool:
    """Does the robot stand with a steady hand force for hold_s seconds?"""
    sim = new_sim(models, mode)
    sim.step(300)
    ramp_hand_force(sim, force_x)
    for _ in range(int(hold_s / 0.5)):
        sim.step(500)
        if sim.snapshot.status != "standing":
            return False
    return True


def scenario_sim(name: str) -> Simulation:
    """Scenario ``name`` headless and unpaced (not started: drive it with step)."""
    spec = load_scenario(name)
    return Simulation(load_models(spec.variant, spec.objects), 0.0, spec)


def run_for(sim: Simulation, seconds: float) -> None:
    """Step ``seconds`` of simulated time; the robot must stand all along."""
    end = sim.data.time + seconds
    while sim.data.time < end - 1e-9:
        sim.step(500)
        assert sim.snapshot.status == "standing", sim.snapshot.fall_reason
