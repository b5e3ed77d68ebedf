"""Scenario files: strict loading, every file runs, and the contacts/scenario API."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.robot.model_loading import load_models
from server.scenarios.loading import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_names,
    scenario_path,
)
from server.sim.loop import Simulation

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
        (
            {
                "description": "x",
                "duration": 5.0,
                "objects": [
                    {"name": "b", "size": [1, 1, 1], "position": [0, 0, 0], "fixed": 1}
                ],
            },
            "true or false",
        ),
        (
            {
                "description": "x",
                "duration": 5.0,
                "objects": [
                    {
                        "name": "b",
                        "size": [1, 1, 1],
                        "position": [0, 0, 0],
                        "fixed": True,
                        "floor_friction": 0.2,
                    }
                ],
            },
            "movable",
        ),
    ],
)
def test_bad_scenarios_are_refused_with_the_allowed_values(
    raw: dict, needle: str
) -> None:
    with pytest.raises(ScenarioError, match=needle):
        parse_scenario("test", raw)


@pytest.mark.parametrize("mu", [0.15, 0.36])
def test_floor_friction_of_a_scenario_object_is_coulombs_law(mu: float) -> None:
    """Oracle: a box pushed horizontally slides iff the push exceeds μ m g (a flat
    box, so it cannot tip first), with μ the scenario's floor_friction — not the
    larger of the two geoms' frictions MuJoCo would otherwise use."""
    raw = {
        "description": "friction check",
        "duration": 5.0,
        "objects": [
            {
                "name": "slab",
                "size": [0.4, 0.4, 0.1],
                "position": [3.0, 0.0, 0.05],
                "mass": 20.0,
                "friction": 0.9,
                "floor_friction": mu,
            }
        ],
    }
    spec = parse_scenario("friction", raw)
    assert spec.objects[0].floor_friction == mu
    model = load_models(spec.variant, spec.objects).mj_model
    slab = model.body("slab").id
    weight = 20.0 * -model.opt.gravity[2]
    for ratio, moves in ((0.8, False), (1.2, True)):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        x0 = data.xpos[slab, 0]
        while data.time < 0.5:
            data.xfrc_applied[slab, 0] = ratio * mu * weight
            mujoco.mj_step(model, data)
        travelled = data.xpos[slab, 0] - x0
        if moves:
            assert travelled > 0.02, (ratio, travelled)
        else:
            assert abs(travelled) < 0.002, (ratio, travelled)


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
    assert state.in_contact == ("left_foot", "right_foot")
    assert state.active == ("left_foot", "right_foot")
    by_config = {c.configuration: c for c in state.configurations}
    # one foot: a feasible CoM exists over that foot, so the switch is reachable
    assert by_config[("left_foot",)].reachable
    assert abs(by_config[("left_foot",)].optimal_com_xy[1] - 0.085) < 0.01
    from server.core.errors import CommandError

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
