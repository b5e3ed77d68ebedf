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
from tests.sim_helpers import run_for, scenario_sim

HANDS = ("left_hand", "right_hand")
TABLE_PRESET = -80.0
"""The panel's "80 N table push": −40 N in x on each hand [N]."""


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
    said = set()
    for _ in range(8):
        run_for(sim, 1.0)
        said |= {a.kind for a in sim.snapshot.health.alerts}
    shift = float(np.linalg.norm(sim.snapshot.com[:2] - com0[:2]))
    print(f"standing, right hand −{pull:.0f} N: CoM moved {100 * shift:.2f} cm")
    assert shift == pytest.approx(follows / 100, abs=0.01)
    # "already here the right wrist sits at its torque limit … it gives way"
    assert "right wrist sits at its torque limit" in " ".join(text.split())
    assert {"joint_limit", "limb_yield"} <= said, said
    assert "arm_right_7_joint" in sim.snapshot.health.saturated
    assert sim.snapshot.status == "standing"


def foot_yaw_deg(sim: Simulation, foot: str) -> float:
    rot = sim.dynamics.frame_rotation(foot)
    return float(np.degrees(np.arctan2(rot[1, 0], rot[0, 0])))


@pytest.mark.slow
def test_standing_exercise_the_arm_gives_way() -> None:
    """Step 2: −100 N at once: the arm gives way (reported), TALOS turns "10–25°"
    on its heels (the right sole; runs differ in the details of the first second)
    and stands; −105 N at once falls "within 2 s"."""
    text = exercise_for("standing").text
    pull = quoted(text, r"At −(\d+) N the\s+right elbow")[0]
    least, most = quoted(text, r"on its heels \((\d+)–(\d+)°\)")
    more, within = quoted(text, r"\(−(\d+) N\) and it falls within (\d+) s")
    sim = scenario_sim("standing")
    run_for(sim, 0.3)
    yaw0 = foot_yaw_deg(sim, "right_foot")
    sim.run(AddForce("right_hand", (-pull, 0.0, 0.0), source="gui:right_hand"))
    said = set()
    for _ in range(10):
        run_for(sim, 1.0)
        said |= {a.kind for a in sim.snapshot.health.alerts}
    turned = abs(foot_yaw_deg(sim, "right_foot") - yaw0)
    print(
        f"standing, −{pull:.0f} N at once: {sim.snapshot.status}, turned {turned:.1f}°"
    )
    assert sim.snapshot.status == "standing"
    assert {"joint_limit", "limb_yield"} <= said, said
    assert least - 2.0 <= turned <= most + 2.0, turned

    sim = scenario_sim("standing")
    run_for(sim, 0.3)
    start = sim.data.time
    sim.run(AddForce("right_hand", (-more, 0.0, 0.0), source="gui:right_hand"))
    while sim.data.time < start + within and sim.snapshot.status != "fallen":
        sim.step(100)
    print(
        f"standing, −{more:.0f} N at once: {sim.snapshot.status} after "
        f"{sim.data.time - start:.2f} s"
    )
    assert sim.snapshot.status == "fallen"


@pytest.mark.slow
def test_standing_exercise_grown_slowly() -> None:
    """Step 2: "10 N more every 3 s" up to −170 N is held (a minute at the top
    would add 30 s of test; 10 s at −170 N, 64 s in all)."""
    text = exercise_for("standing").text
    step, every = quoted(text, r"(\d+) N more every (\d+) s")
    top = quoted(text, r"holds −(\d+) N, its arm")[0]
    sim = scenario_sim("standing")
    run_for(sim, 0.3)
    force = 0.0
    while force < top:
        force = min(top, force + step)
        sim.run(
            AddForce(
                "right_hand",
                (-force, 0.0, 0.0),
                source="gui:right_hand",
                replaces=("gui:right_hand",),
            )
        )
        run_for(sim, every)
        assert sim.snapshot.status == "standing", (force, sim.data.time)
    run_for(sim, 10.0)
    print(f"standing, −{top:.0f} N in {step:.0f} N steps: {sim.snapshot.status}")
    assert sim.snapshot.status == "standing"


@pytest.mark.slow
def test_foot_push_exercise_after_the_script() -> None:
    text = exercise_for("foot_push").text
    moved, moved_tol = quoted(text, r"foot moves about (\d+) cm \(± (\d+) cm\)")
    turned, turned_tol = quoted(text, r"turns about (\d+) N \(± (\d+) N\) backwards")
    hand_change = quoted(text, r"changes by under (\d+) N")[0]
    sim = scenario_sim("foot_push")
    run_for(sim, 40.0)
    assert sim.balance_controller.balancing == ("left_foot", "right_hand")

    def hand() -> np.ndarray:
        return np.array(sim.snapshot.controller.contact_wrenches["right_hand"][:3])

    foot0 = sim.dynamics.frame_position("right_foot").copy()
    left0 = sim.snapshot.foot_wrenches["left_foot"][:3].copy()
    hand0 = hand()
    sim.run(AddForce("right_foot", (100.0, 0.0, 0.0), source="gui:right_foot"))
    run_for(sim, 6.0)
    foot_dx = sim.dynamics.frame_position("right_foot")[0] - foot0[0]
    left_dfx = sim.snapshot.foot_wrenches["left_foot"][0] - left0[0]
    hand_change_n = float(np.linalg.norm(hand() - hand0))
    print(
        f"foot_push +100 N: foot {100 * foot_dx:.1f} cm, left foot fx "
        f"{left_dfx:+.1f} N, hand {hand_change_n:.1f} N"
    )
    assert foot_dx == pytest.approx(moved / 100, abs=moved_tol / 100)
    assert -left_dfx == pytest.approx(turned, abs=turned_tol)
    assert hand_change_n < hand_change


@pytest.mark.slow
def test_standing_exercise_sideways_push_limit() -> None:
    """Step 3: "A steady 50 N sideways at the torso is held (tests/sim/test_holds.py,
    a minute); near 100 N the robot falls within 2 s"."""
    text = exercise_for("standing").text
    near, within = quoted(text, r"near (\d+) N the robot falls within (\d+) s")
    sim = scenario_sim("standing")
    run_for(sim, 0.3)
    start = sim.data.time
    sim.run(AddForce("torso", (0.0, near, 0.0), source="gui:torso"))
    while sim.data.time < start + within + 1e-9 and sim.snapshot.status != "fallen":
        sim.step(100)
    after = sim.data.time - start
    print(f"torso {near:.0f} N sideways: {sim.snapshot.status} after {after:.2f} s")
    assert sim.snapshot.status == "fallen"


@pytest.mark.slow
def test_box_carry_25kg_exercise() -> None:
    """Step 1: the variant's CoM moves back "about 4 cm" and the margin stays large;
    step 2: stock TALOS with the 25 kg preset: the torso pitch at its limit, the
    torso "folds forward about 45°", the feet still balance."""
    text = exercise_for("box_carry_25kg").text
    back = quoted(text, r"moves back by about (\d+) cm")[0]
    fold = quoted(text, r"folds forward about (\d+)°")[0]
    sim = scenario_sim("box_carry_25kg")
    run_for(sim, 6.0)
    before = sim.snapshot.com[0]
    run_for(sim, 12.0)
    shift = before - sim.snapshot.com[0]
    margin = sim.snapshot.health.margin
    print(f"25 kg on the variant: CoM back {100 * shift:.2f} cm, margin {margin:.0f} N")
    assert shift == pytest.approx(back / 100, abs=0.01)
    assert margin is not None and margin > 200.0  # "stays large": over 200 N
    stock = scenario_sim("standing")
    run_for(stock, 0.3)
    half = (0.0, 0.0, -245.0 / 2)  # the panel's "25 kg box in the hands"
    stock.run(
        AddForces(
            tuple(
                AddForce(h, half, source="preset:hands", replaces=("preset:hands",))
                for h in HANDS
            )
        )
    )
    run_for(stock, 6.0)
    torso = mujoco_body_z(stock, "torso_2_link")
    tilt = float(np.degrees(np.arccos(np.clip(torso[2], -1.0, 1.0))))
    print(f"stock TALOS, 25 kg preset: torso tilted {tilt:.1f}°")
    assert "torso_2_joint" in stock.snapshot.health.saturated
    assert tilt == pytest.approx(fold, abs=10.0)


def mujoco_body_z(sim: Simulation, body: str) -> np.ndarray:
    """The z axis of a MuJoCo body in the world."""
    import mujoco

    bid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, body)
    return sim.data.xmat[bid].reshape(3, 3)[:, 2]


@pytest.mark.slow
@pytest.mark.parametrize("extra_kg", [0.0, 2.0])
def test_box_carry_largest_box_without_saturation(extra_kg: float) -> None:
    """box_carry's description: its box is "the largest box stock TALOS carries in
    this posture with no joint saturated"; 2 kg more "saturates the torso pitch"."""
    from dataclasses import replace

    spec = load_scenario("box_carry")
    heavier = quoted(spec.description, r"\((\d+) kg saturates the torso pitch")[0]
    box = next(o for o in spec.objects if o.name == "box")
    assert heavier == box.mass + 2.0
    objects = tuple(
        replace(o, mass=o.mass + extra_kg) if o.name == "box" else o
        for o in spec.objects
    )
    spec = replace(spec, objects=objects)
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    saturated: set[str] = set()
    while sim.data.time < 19.0:  # held from 6.5 s to 19.5 s
        sim.step(100)
        if sim.data.time > 6.5:
            saturated |= set(sim.snapshot.health.saturated)
    assert sim.snapshot.status == "standing"
    print(f"box {box.mass + extra_kg:.0f} kg: saturated {sorted(saturated)}")
    if extra_kg == 0.0:
        assert not saturated
    else:
        assert "torso_2_joint" in saturated
