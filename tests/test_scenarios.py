"""Scenario files: strict loading, every file runs, and the contacts/scenario API."""

from __future__ import annotations

import numpy as np
import pytest

from server.model_loading import load_models
from server.scenario_loading import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_names,
    scenario_path,
)
from server.simulation import Simulation

SMOKE_SECONDS = 3.0


def test_scenario_files_exist() -> None:
    assert {"standing", "contact_switching"} <= set(scenario_names())


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_builds_steps_and_stays_finite(name: str) -> None:
    """mujoco_playground-style smoke test over every file in scenarios/."""
    spec = load_scenario(name)
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    sim.step(int(SMOKE_SECONDS / sim.dt))
    snap = sim.snapshot
    assert np.all(np.isfinite(snap.body_xpos)) and np.all(
        np.isfinite(snap.joint_angles)
    )
    assert snap.status == "standing", snap.fall_reason
    assert snap.scenario == name


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        ({"description": "x", "duration": 1.0, "colour": "red"}, "allowed"),
        ({"description": "x"}, "duration"),
        ({"description": "x", "duration": -1.0}, "duration"),
        ({"description": "x", "duration": 1.0, "variant": "atlas"}, "valid"),
        (
            {"description": "x", "duration": 1.0, "controller": {"mode": "magic"}},
            "mode",
        ),
        (
            {
                "description": "x",
                "duration": 1.0,
                "contacts": {"balancing": ["left_knee"]},
            },
            "left_foot",
        ),
        (
            {
                "description": "x",
                "duration": 5.0,
                "events": [{"time": 1.0, "action": "teleport"}],
            },
            "action",
        ),
        (
            {
                "description": "x",
                "duration": 5.0,
                "events": [{"time": 1.0, "action": "force", "body": "torso"}],
            },
            "force",
        ),
        (
            {
                "description": "x",
                "duration": 5.0,
                "objects": [{"name": "box", "size": [1, 1], "position": [0, 0, 0]}],
            },
            "size",
        ),
    ],
)
def test_bad_scenarios_are_refused_with_the_allowed_values(
    raw: dict, needle: str
) -> None:
    with pytest.raises(ScenarioError, match=needle):
        parse_scenario("test", raw)


@pytest.mark.parametrize(
    "name", ["../standing", "/etc/passwd", "Standing", "stand ing", "", "nope"]
)
def test_scenario_names_are_never_paths(name: str) -> None:
    with pytest.raises(ScenarioError, match="available"):
        scenario_path(name)


def test_contact_state_and_refused_switch() -> None:
    spec = load_scenario("standing")
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    sim.step(300)
    state = sim.contact_state()
    assert state["in_contact"] == ["left_foot", "right_foot"]
    assert state["active"] == ["left_foot", "right_foot"]
    by_config = {tuple(c["configuration"]): c for c in state["configurations"]}
    # one foot: a feasible CoM exists over that foot, so the switch is reachable
    assert by_config[("left_foot",)]["reachable"]
    assert abs(by_config[("left_foot",)]["optimal_com_xy"][1] - 0.085) < 0.01
    from server.errors import CommandError

    with pytest.raises(CommandError, match="Not in contact"):
        sim.start_contact_switch(["left_foot", "right_hand"])
    with pytest.raises(CommandError, match="foot"):
        sim.start_contact_switch(["right_hand"])
    assert sim.balance_controller.switch is None  # nothing changed


def test_switch_to_one_foot_shifts_the_com_over_it() -> None:
    """Algorithm 1 from two feet to the left foot: the CoM ends over the left sole."""
    spec = load_scenario("standing")
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    sim.step(300)
    sim.start_contact_switch(["left_foot"])
    for _ in range(24):
        sim.step(500)
        if sim.balance_controller.switch is None:
            break
    snap = sim.snapshot
    assert sim.balance_controller.balancing == ("left_foot",)
    assert "right_foot" in sim.balance_controller.interacting  # freed, can be lifted
    left = sim.dynamics.frame_position("left_foot")
    assert abs(snap.com[1] - left[1]) < 0.03
    assert snap.status == "standing"
