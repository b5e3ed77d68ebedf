"""Each exercise done as written, and the numbers the lessons quote, measured.

The exercises are run through the simulation's commands — the ones the panel's
buttons and the API send (``AddForces`` of the presets, ``ConfigureController``,
``SwitchContacts``) — on real MuJoCo, Pinocchio and piqp, unpaced. The expected
numbers and tolerances are read from the lesson texts themselves, so a text that
drifts from the lab fails here.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from server.robot.model_loading import load_models
from server.scenarios.lessons import CONCEPTS, exercise_for
from server.scenarios.loading import load_scenario
from server.sim.commands import (
    AddForce,
    AddForces,
    ClearForces,
    ConfigureController,
    GetContactState,
    SwitchContacts,
)
from server.sim.loop import Simulation
from server.stability.wrenches import zmp_of_wrenches

HANDS = ("left_hand", "right_hand")
TABLE_PRESET = -80.0
"""The panel's "80 N table push": −40 N in x on each hand [N]."""


def scenario_sim(name: str) -> Simulation:
    spec = load_scenario(name)
    return Simulation(load_models(spec.variant, spec.objects), 0.0, spec)


def run_for(sim: Simulation, seconds: float) -> None:
    end = sim.data.time + seconds
    while sim.data.time < end - 1e-9:
        sim.step(500)
        assert sim.snapshot.status == "standing", sim.snapshot.fall_reason


def quoted(text: str, pattern: str) -> tuple[float, ...]:
    """The numbers of the first match of ``pattern`` in a lesson text."""
    match = re.search(pattern, " ".join(text.split()))
    assert match, f"the text no longer says {pattern!r}"
    return tuple(float(g) for g in match.groups())


def table_preset() -> AddForces:
    half = (TABLE_PRESET / 2, 0.0, 0.0)
    source = "preset:hands"
    return AddForces(
        tuple(AddForce(h, half, source=source, replaces=(source,)) for h in HANDS)
    )


def measured_zmp(sim: Simulation) -> np.ndarray:
    snap = sim.snapshot
    pairs = [(sim.dynamics.frame_position(f), w) for f, w in snap.foot_wrenches.items()]
    return zmp_of_wrenches(pairs)


def hand_height(sim: Simulation) -> float:
    soles = np.mean([sim.dynamics.frame_position(f)[2] for f in sim.feet])
    return float(np.mean([sim.dynamics.frame_position(h)[2] for h in HANDS]) - soles)


@pytest.mark.slow
def test_table_push_exercise_after_the_scripted_push() -> None:
    text = exercise_for("table_push").text
    h_text = quoted(text, r"h ≈ ([\d.]+) m")[0]
    shift_text, shift_tol = quoted(text, r"about (\d+) cm \(± (\d+) cm\), while")
    still = quoted(text, r"stays put \(within (\d+) cm\)")[0]
    zmp_text, zmp_tol = quoted(text, r"ZMP moves about (\d+) cm \(± (\d+) cm\)")
    sim = scenario_sim("table_push")
    run_for(sim, 16.0)  # "from 16 s on"
    state = sim.run(GetContactState())
    assert not {"left_hand", "right_hand"} & set(state.in_contact), "hands let go"
    assert hand_height(sim) == pytest.approx(h_text, abs=0.01)
    results = {}
    for mode in ("giwc", "com_compliance"):
        sim.run(ClearForces())
        sim.run(ConfigureController(mode))
        run_for(sim, 4.0)
        com0, zmp0 = sim.snapshot.com.copy(), measured_zmp(sim)
        sim.run(table_preset())
        run_for(sim, 8.0)
        results[mode] = (
            sim.snapshot.com[0] - com0[0],
            measured_zmp(sim)[0] - zmp0[0],
            measured_zmp(sim),
        )
    print({m: (round(c, 4), round(z, 4)) for m, (c, z, _) in results.items()})
    com_shift, _, zmp = results["giwc"]
    assert com_shift == pytest.approx(shift_text / 100, abs=shift_tol / 100)
    feet = [sim.dynamics.frame_position(f) for f in sim.feet]
    heel = min(p[0] for p in feet) - 0.105
    assert heel < zmp[0] < max(p[0] for p in feet) + 0.105  # "stays inside"
    com_shift, zmp_shift, zmp = results["com_compliance"]
    assert abs(com_shift) < still / 100
    assert -zmp_shift == pytest.approx(zmp_text / 100, abs=zmp_tol / 100)
    assert zmp[0] > heel


@pytest.mark.slow
def test_com_region_lesson_the_80_n_push_standing() -> None:
    """The lesson's 80 N on the hands h ≈ 0.74 m above the soles of the standing
    robot: the CoM moves forward by what it says it measured."""
    lesson = next(c for c in CONCEPTS if c.key == "com_region").text
    h_text = quoted(lesson, r"hands h ≈ ([\d.]+) m")[0]
    measured = quoted(lesson, r"measured in the lab: ([\d.]+) cm")[0]
    sim = scenario_sim("standing")
    run_for(sim, 1.0)
    assert hand_height(sim) == pytest.approx(h_text, abs=0.01)
    com0 = sim.snapshot.com.copy()
    sim.run(table_preset())
    run_for(sim, 8.0)
    shift = sim.snapshot.com[0] - com0[0]
    print(f"standing, 80 N table preset: CoM +{shift * 100:.2f} cm")
    assert shift == pytest.approx(measured / 100, abs=0.005)


@pytest.mark.slow
def test_contact_switching_exercise_as_written() -> None:
    text = exercise_for("contact_switching").text
    available = quoted(text, r"second switch is done, at about (\d+) s")[0]
    within = quoted(text, r"within (\d+) cm")[0]
    sim = scenario_sim("contact_switching")
    run_for(sim, 16.5)
    spot = sim.dynamics.frame_position("right_foot").copy()
    # the buttons are disabled while the script's switches run ...
    first_free = None
    while sim.data.time < 40.0:
        run_for(sim, 0.5)
        state = sim.run(GetContactState())
        if sim.data.time > 17.5 and any(c.reachable for c in state.configurations):
            first_free = sim.data.time
            break
        assert (
            all(
                c.reason in ("a switch is in progress", "active configuration")
                for c in state.configurations
            )
            or sim.data.time < 17.5
        )
    print(f"buttons available from t = {first_free} s")
    # ... and become available when the second switch is done, "at about" 26 s
    assert first_free is not None and abs(first_free - available) <= 1.5
    assert sim.balance_controller.balancing == ("left_foot", "right_hand")
    # 2. "Switch to left foot"
    sim.run(SwitchContacts(("left_foot",)))
    wait_done(sim)
    assert sim.balance_controller.balancing == ("left_foot",)
    state = sim.run(GetContactState())
    # "The list now offers the way back first"
    assert set(state.configurations[1].configuration) == {"left_foot", "right_hand"}
    # 3. "Put right foot down: left foot + right foot"
    both = next(
        c
        for c in state.configurations
        if set(c.configuration) == {"left_foot", "right_foot"}
    )
    assert both.reachable
    sim.run(SwitchContacts(both.configuration))
    wait_done(sim)
    run_for(sim, 20.0)  # "the robot stands"
    assert sim.balance_controller.balancing == ("left_foot", "right_foot")
    foot = sim.dynamics.frame_position("right_foot")
    assert np.linalg.norm(foot[:2] - spot[:2]) < within / 100


def wait_done(sim: Simulation, limit: float = 40.0) -> None:
    end = sim.data.time + limit
    while sim.data.time < end:
        run_for(sim, 0.5)
        if (
            sim.balance_controller.switch is None
            and not sim.run(GetContactState()).touchdown
        ):
            return
    raise AssertionError("the switch did not end")


@pytest.mark.slow
def test_box_carry_exercise_com_shift() -> None:
    """ "moves the CoM back by about … ≈ 1.5 cm": the CoM plot while held."""
    text = exercise_for("box_carry").text
    predicted = quoted(text, r"≈ ([\d.]+) cm\. Compare")[0]
    sim = scenario_sim("box_carry")
    run_for(sim, 6.0)
    before = sim.snapshot.com[0]
    run_for(sim, 12.0)  # held from 6.5 s
    held = sim.snapshot.com[0]
    print(f"box_carry: CoM back {100 * (before - held):.2f} cm")
    assert before - held == pytest.approx(predicted / 100, abs=0.005)


@pytest.mark.slow
def test_standing_exercise_hand_pull_com_shift() -> None:
    """Step 2: −80 N in x at ``right_hand``: the CoM follows "about 5 cm"."""
    text = exercise_for("standing").text
    pull = quoted(text, r"\*\*Fx\*\* to −(\d+) N")[0]
    follows = quoted(text, r"the CoM follows them \(about (\d+) cm\)")[0]
    sim = scenario_sim("standing")
    run_for(sim, 1.0)
    com0 = sim.snapshot.com.copy()
    sim.run(AddForce("right_hand", (-pull, 0.0, 0.0), source="gui:right_hand"))
    run_for(sim, 8.0)
    shift = float(np.linalg.norm(sim.snapshot.com[:2] - com0[:2]))
    print(f"standing, right hand −{pull:.0f} N: CoM moved {100 * shift:.2f} cm")
    assert shift == pytest.approx(follows / 100, abs=0.01)
