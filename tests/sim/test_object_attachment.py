"""Objects held and carried (server/sim/objects.py), in real MuJoCo.

Oracles: a welded object does not jump when attached (the weld takes its current
pose), a world-held one stays put under gravity, a released one falls freely
(z drop = g t² / 2), a hand-carried one loads the hand compliances with its weight.
Bad attach commands change nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from server.core.errors import CommandError
from server.robot.model_loading import load_models
from server.scenarios.loading import ScenarioError, parse_scenario
from server.sim.loop import Simulation

BOX = {
    "name": "box",
    "size": [0.3, 0.8, 0.2],
    "position": [0.127, 0.0, 0.74],
    "mass": 6.0,
    "attached_to": ["world"],
    "robot_collision": False,
}


def make_sim(**box: object) -> Simulation:
    raw = {
        "description": "attachment test",
        "duration": 10.0,
        "objects": [{**BOX, **box}],
    }
    spec = parse_scenario("attachment", raw)
    return Simulation(load_models(spec.variant, spec.objects), 0.0, spec)


def box_position(sim: Simulation) -> np.ndarray:
    return sim.data.xpos[sim.model.body("box").id].copy()


@pytest.fixture(scope="module")
def sim() -> Simulation:
    return make_sim()


def test_a_world_held_box_stays_put_then_falls_freely_when_released(sim) -> None:
    sim.reset()
    start = box_position(sim)
    sim.step(500)
    assert np.abs(box_position(sim) - start).max() < 1e-3
    sim.attachments.attach(sim.data, "box", [])
    released = box_position(sim)
    sim.step(200)  # 0.2 s: no contact yet (the box starts 0.64 m above the floor)
    drop = released[2] - box_position(sim)[2]
    assert drop == pytest.approx(0.5 * 9.81 * 0.2**2, rel=0.03)


def test_the_hands_take_the_box_without_a_jump_and_carry_its_weight(sim) -> None:
    sim.reset()
    sim.step(1000)
    before = box_position(sim)
    sim.attachments.attach(sim.data, "box", ["left_hand", "right_hand"])
    sim.step(1)
    assert np.abs(box_position(sim) - before).max() < 1e-3  # no jump
    assert sim.attachments.state["box"] == ("left_hand", "right_hand")
    sim.step(9000)  # the hand compliances settle (slowly: time constant ~3 s)
    assert sim.snapshot.status == "standing"
    wrenches = sim.snapshot.controller.interaction_wrenches
    lift = -(wrenches["left_hand"][2] + wrenches["right_hand"][2])
    assert lift == pytest.approx(6.0 * 9.81, rel=0.1)


@pytest.mark.parametrize(
    ("obj", "holders", "needle"),
    [
        ("crate", ["world"], "Unknown movable object"),
        ("box", ["left_foot"], "distinct names"),
        ("box", ["world", "world"], "distinct names"),
        ("box", "world", "list of names"),
    ],
)
def test_bad_attach_commands_are_refused_and_change_nothing(
    sim, obj: str, holders: object, needle: str
) -> None:
    sim.reset()
    active = sim.data.eq_active.copy()
    with pytest.raises(CommandError, match=needle):
        sim.attachments.attach(sim.data, obj, holders)  # type: ignore[arg-type]
    assert np.array_equal(sim.data.eq_active, active)
    assert sim.attachments.state["box"] == ("world",)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"attached_to": ["nobody"]}, "distinct names"),
        ({"fixed": True}, "movable"),
        ({"robot_collision": "no"}, "true or false"),
    ],
)
def test_bad_attachment_keys_in_a_scenario_are_refused(
    change: dict, needle: str
) -> None:
    raw = {"description": "x", "duration": 5.0, "objects": [{**BOX, **change}]}
    with pytest.raises(ScenarioError, match=needle):
        parse_scenario("x", raw)


def test_attach_events_must_name_a_movable_object() -> None:
    raw = {
        "description": "x",
        "duration": 5.0,
        "objects": [BOX],
        "events": [{"time": 1.0, "action": "attach", "object": "crate", "to": []}],
    }
    with pytest.raises(ScenarioError, match="movable object of this scenario: box"):
        parse_scenario("x", raw)
