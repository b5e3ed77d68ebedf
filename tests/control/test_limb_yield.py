"""A saturated free limb's compliance yields (server/control/interaction_compliance.py):
the limbs' joints from the model's kinematic tree, the yield's first-order slide
in closed form, and a touching limb that does not yield."""

from __future__ import annotations

import numpy as np
import pytest

from server.control.balance_controller import limb_joints
from server.control.interaction_compliance import (
    RETURN_SHARE,
    YIELD_RATE,
    InteractionCompliances,
)
from tests.sim_helpers import scenario_sim


@pytest.fixture(scope="module")
def sim():
    return scenario_sim("standing")


def test_each_limb_owns_its_arm_or_leg(sim) -> None:
    ctrl = sim.balance_controller
    limbs = limb_joints(ctrl.dyn, tuple(ctrl.ee))
    names = ctrl.joint_names
    for ee, prefix in (
        ("left_hand", "arm_left_"),
        ("right_hand", "arm_right_"),
        ("left_foot", "leg_left_"),
        ("right_foot", "leg_right_"),
    ):
        got = sorted(names[i] for i in limbs[ee])
        expected = sorted(n for n in names if n.startswith(prefix))
        assert got == expected, (ee, got)
    # the torso is shared by both arms: nobody's limb
    assert not any("torso" in names[i] for idx in limbs.values() for i in idx)


def compliances(stiffness: float = 600.0) -> InteractionCompliances:
    comp = InteractionCompliances(2)
    comp.dt = 0.001
    comp._gain_floats = (stiffness, 0.0, 0.0, 0.0)
    return comp


def test_a_limb_that_gives_way_goes_limp_then_comes_back() -> None:
    comp = compliances()
    target = np.array([0.3, -0.4, 0.8])
    hand = np.array([0.1, -0.4, 0.9])  # 0.224 m × 600 N/m = 134 N > 100 N
    ticks = 100
    for _ in range(ticks):
        comp.yield_step("right_hand", True, hand, target, 100.0)
    # x_d + offset → hand, a first-order slide: 1 − (1 − rate dt)^ticks of the way
    share = 1.0 - (1.0 - YIELD_RATE * comp.dt) ** ticks
    np.testing.assert_allclose(comp.offsets["right_hand"], share * (hand - target))
    moved = comp.offsets["right_hand"].copy()
    for _ in range(ticks):  # no longer saturated: back, ten times slower
        comp.yield_step("right_hand", False, hand, target, 100.0)
    back = (1.0 - RETURN_SHARE * YIELD_RATE * comp.dt) ** ticks
    np.testing.assert_allclose(comp.offsets["right_hand"], back * moved)
    for _ in range(10_000):  # ... until it is back: the yield ends
        comp.yield_step("right_hand", False, hand, target, 100.0)
    assert "right_hand" not in comp.offsets


def test_a_limb_that_holds_at_its_limit_keeps_its_target() -> None:
    """Saturated, but the spring asks for less than the bound: it holds."""
    comp = compliances()
    for _ in range(100):  # 0.15 m × 600 N/m = 90 N < 100 N
        comp.yield_step(
            "right_hand", True, np.array([0.15, 0.0, 0.0]), np.zeros(3), 100.0
        )
    assert "right_hand" not in comp.offsets


def test_a_limb_touching_a_surface_does_not_yield() -> None:
    comp = compliances()
    comp.touching = frozenset({"left_hand"})
    for _ in range(50):
        comp.yield_step("left_hand", True, np.ones(3), np.zeros(3), 100.0)
    assert "left_hand" not in comp.offsets


def test_a_pull_beyond_the_arm_yields_and_the_law_counts_the_real_force(sim) -> None:
    """−100 N on the free right hand, ramped over 10 s (more than its elbow can
    hold, about 85–90 N): the arm gives way, and then the balancing law's F_int
    of that hand is the force applied, not the spring's command."""
    sim.step(300)
    ctrl = sim.balance_controller
    sim.configure_controller(
        None, {"measured_interaction": 1.0, "arm_yield_force": 100.0}
    )
    start = sim.data.time
    while sim.data.time < start + 14.0:
        pull = -100.0 * min(1.0, (sim.data.time - start) / 10.0)
        sim.add_force("right_hand", (pull, 0.0, 0.0), source="test", replaces=("test",))
        sim.step(100)
    assert sim.snapshot.status == "standing"
    assert np.linalg.norm(ctrl.compliances.offsets["right_hand"]) > 0.1
    row = ctrl.interacting.index("right_hand")
    law = ctrl.compliances.law_wrenches[row]
    assert abs(law[0] + 100.0) < 5.0 and np.abs(law[1:3]).max() < 5.0, law
    assert any(a.kind == "limb_yield" for a in sim.snapshot.health.alerts)
    sim.clear_forces("test")
