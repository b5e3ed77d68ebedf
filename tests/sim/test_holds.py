"""Balance that lasts: the loads the lessons and the GUI suggest, held for a minute
of simulated time (unpaced, real MuJoCo, Pinocchio, piqp), or, where TALOS's
joints cannot, the state says what gives way before the robot falls.

The falls these guard against came after 15–60 s, never in the first 10 s: the
feet crept in yaw under a steady yaw moment (MuJoCo's soft friction) until the
controller's contact model no longer matched the soles (README, "Balance that
lasts").
"""

from __future__ import annotations

import pytest

from server.sim.loop import Simulation
from tests.sim_helpers import scenario_sim

HOLD = 60.0
"""Simulated seconds every case must stand [s]."""


def run_until(sim: Simulation, t_end: float) -> list[tuple[float, str, tuple]]:
    """Step to ``t_end`` [s]; (time, status, alerts) once per simulated second."""
    log = []
    while sim.data.time < t_end - 1e-9:
        sim.step(1000)
        snap = sim.snapshot
        log.append((snap.time, snap.status, snap.health.alerts))
        if snap.status == "fallen":
            break
    return log


@pytest.mark.slow
@pytest.mark.parametrize(
    ("body", "force", "point"),
    [
        ("right_hand", (-80.0, 0.0, 0.0), None),  # the standing lesson's −80 N
        ("torso", (0.0, 50.0, 0.0), None),  # the lesson's steady sideways push
        ("torso", (0.0, 37.0, 0.0), (0.2, 0.0, 0.0)),  # a shift-drag off the origin
    ],
    ids=["hand -80 N", "torso 50 N sideways", "torso 37 N off-centre"],
)
def test_a_steady_push_is_held_for_a_minute(
    body: str, force: tuple, point: tuple | None
) -> None:
    sim = scenario_sim("standing")
    sim.step(300)
    sim.add_force(body, force, point, source="test")
    log = run_until(sim, HOLD)
    assert log[-1][1] == "standing", log[-1]
    assert sim.data.time >= HOLD - 1e-6


@pytest.mark.slow
def test_table_push_left_running_stands() -> None:
    """The scripted push (16 s), then 44 s with nothing to do: no fall."""
    sim = scenario_sim("table_push")
    log = run_until(sim, HOLD)
    assert log[-1][1] == "standing", log[-1]


@pytest.mark.slow
def test_one_foot_then_the_hand_onto_the_wall_stands() -> None:
    """contact_switching's script, then *Switch to left foot*, then the GUI's
    *Right hand onto the wall* (the scenario's own move target)."""
    sim = scenario_sim("contact_switching")
    run_until(sim, 30.0)
    assert sim.snapshot.status == "standing"
    sim.start_contact_switch(["left_foot"])
    log = run_until(sim, 40.0)
    assert log[-1][1] == "standing" and sim.balance_controller.balancing == (
        "left_foot",
    )
    sim.move_end_effector("right_hand", (0.13, -0.625, 0.80), 2.0)
    log = run_until(sim, 40.0 + HOLD / 2)
    assert log[-1][1] == "standing", log[-1]


@pytest.mark.slow
@pytest.mark.parametrize("ramp", [0.0, 10.0], ids=["at once", "ramped over 10 s"])
def test_beyond_the_arm_it_gives_way_says_so_and_stands(ramp: float) -> None:
    """−100 N backward on one hand is more than TALOS's right arm can hold against
    (elbow, wrist): the arm gives way (``arm_yield_force``), the balancing law counts
    the force really pulling (``measured_interaction``), the state says so in
    words, and TALOS stands for the minute — whether the pull comes at once or
    grows over 10 s (``bench_holds`` runs both for two minutes). The paper's
    controller falls in both: at about 14 s and 18 s."""
    sim = scenario_sim("standing")
    sim.step(300)
    sim.add_force("right_hand", (-100.0, 0.0, 0.0), source="test", ramp=ramp)
    log = run_until(sim, HOLD)
    assert log[-1][1] == "standing" and sim.data.time >= HOLD - 1e-6, log[-1]
    said = [a.message for _, _, alerts in log for a in alerts if a.kind == "limb_yield"]
    assert any("right hand" in m for m in said), "the yield was never reported"


@pytest.mark.slow
def test_a_load_the_torso_cannot_hold_is_reported_not_green() -> None:
    """The 25 kg box preset on the stock robot: the torso pitch saturates and the
    torso folds; the state names the joint instead of a plain margin."""
    sim = scenario_sim("standing")
    sim.step(300)
    for hand in ("left_hand", "right_hand"):
        sim.add_force(hand, (0.0, 0.0, -122.5), source="preset", replaces=())
    run_until(sim, 8.0)
    alerts = sim.snapshot.health.alerts
    assert any(
        a.kind == "joint_limit" and "torso_2_joint" in a.message for a in alerts
    ), alerts
