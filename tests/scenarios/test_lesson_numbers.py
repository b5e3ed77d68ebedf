"""The fixed numbers the lessons and the scenario descriptions quote, against the
model, the scenario files and the drawing constants they describe (the measured
ones are in tests/scenarios/test_exercises.py, tests/sim/test_holds.py and
``python -m benchmarks bench_holds``)."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest

import server.scenarios.lessons as lessons
from server.control.config import FOOT_CONTACT, HAND_CONTACT
from server.robot.model_loading import load_models
from server.scenarios.loading import load_scenario
from server.view.overlays.giwc_slice import SLICE_CLIP, SLICE_NEWTONS_PER_METRE
from server.view.overlays.nodes import MAP_SCALE

G = 9.81


def text_of(key: str) -> str:
    lesson = next(x for x in lessons.all_lessons() if x.key == key)
    return " ".join(lesson.text.split())


def numbers(text: str, pattern: str) -> tuple[float, ...]:
    match = re.search(pattern, " ".join(text.split()))
    assert match, f"the text no longer says {pattern!r}"
    return tuple(float(g) for g in match.groups())


@pytest.fixture(scope="module")
def talos():
    return load_models("talos")


def test_robot_figures(talos) -> None:
    mass, weight, length, width = numbers(
        lessons.__doc__,
        r"TALOS \(([\d.]+) kg, weight m g ≈ (\d+) N, soles ([\d.]+) × ([\d.]+) m\)",
    )
    model = talos.mj_model
    robot_mass = sum(
        model.body_mass[b]
        for b in range(model.nbody)
        if model.body_rootid[b] == model.body_rootid[1]
    )
    assert robot_mass == pytest.approx(mass, abs=0.05)
    assert robot_mass * G == pytest.approx(weight, abs=1.0)
    feet = [e for e in talos.config.end_effectors if e.kind == "foot"]
    for foot in feet:
        assert 2 * foot.half_extents[0] == pytest.approx(length)
        assert 2 * foot.half_extents[1] == pytest.approx(width)


def test_drawing_scales_and_friction() -> None:
    assert numbers(text_of("support_polygon"), r"([\d.]+) times larger")[0] == MAP_SCALE
    scale, clip = numbers(text_of("giwc_slice"), r"1 m = (\d+) N, clipped at (\d+) N")
    assert (scale, clip) == (SLICE_NEWTONS_PER_METRE, SLICE_CLIP)
    assert numbers(text_of("contact_forces"), r"\(μ = ([\d.]+)\)")[0] == (
        FOOT_CONTACT.friction
    )


def test_the_arithmetic_of_the_com_region_lesson() -> None:
    text = text_of("com_region")
    force, h, moment = numbers(text, r"moment of (\d+) N × ([\d.]+) m ≈ (\d+) N·m")
    assert force * h == pytest.approx(moment, abs=0.5)
    moment2, weight, shift = numbers(text, r"= (\d+) / (\d+) ≈ ([\d.]+) cm")
    assert 100 * moment2 / weight == pytest.approx(shift, abs=0.05)


def test_the_box_figures() -> None:
    text = text_of("box_carry")
    force, d, weight, shift = numbers(text, r"≈ (\d+) × ([\d.]+) / (\d+) ≈ ([\d.]+) cm")
    spec = load_scenario("box_carry")
    box = next(o for o in spec.objects if o.name == "box")
    assert box.mass == numbers(text, r"a (\d+) kg box")[0]
    assert box.mass * G == pytest.approx(force, abs=0.5)
    # d: the box's centre in front of the soles' centres (x = -0.0088 m)
    assert box.position[0] + 0.0088 == pytest.approx(d, abs=0.005)
    assert 100 * force * d / weight == pytest.approx(shift, abs=0.05)
    strong = load_scenario("box_carry_25kg")
    big = next(o for o in strong.objects if o.name == "box")
    text25 = text_of("box_carry_25kg")
    kg, newtons = numbers(text25, r"carried (\d+) kg \((\d+) N\)")
    assert big.mass == kg and big.mass * G == pytest.approx(newtons, abs=0.5)


def test_torso_pitch_limit(talos) -> None:
    model = talos.mj_model
    limit = numbers(text_of("box_carry_25kg"), r"``torso_2_joint``, (\d+) N·m")[0]
    act = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "torso_2_joint")
    if act < 0:  # actuators named after their joints or not: find by transmission
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "torso_2_joint")
        act = int(np.flatnonzero(model.actuator_trnid[:, 0] == joint)[0])
    assert model.actuator_ctrlrange[act, 1] == pytest.approx(limit, abs=0.5)
    desc = load_scenario("box_carry").description
    assert numbers(desc, r"torso pitch, (\d+) N·m")[0] == pytest.approx(limit, abs=0.5)


def test_coulomb_figures_of_the_scenario_descriptions() -> None:
    table = load_scenario("table_push")
    obj = table.objects[0]
    quoted = numbers(table.description, r"about (\d+) N to slide it")[0]
    assert obj.floor_friction * obj.mass * G == pytest.approx(quoted, abs=0.5)
    push = load_scenario("foot_push")
    ext = next(o for o in push.objects if o.name == "extinguisher")
    assert ext.mass == numbers(push.description, r"a ([\d.]+) kg object")[0]
    assert numbers(push.description, r"capped at (\d+) N")[0] == (
        HAND_CONTACT.max_normal_force
    )


def test_arm_limits_of_the_feasible_region_lesson(talos) -> None:
    """The joint limits, the share and the fixed cap the lesson quotes."""
    from server.control.stance import ACTUATION_SHARE

    text = text_of("feasible_region")
    elbow, wrist = numbers(
        text, r"elbow gives at most ([\d.]+) N·m and the first wrist joint ([\d.]+) N·m"
    )
    (share,) = numbers(text, r"\((\d+) % of each")
    (cap,) = numbers(text, r"instead of the fixed (\d+) N")
    model = talos.mj_model
    for side in ("left", "right"):
        for joint, limit in ((4, elbow), (5, wrist)):
            name = f"arm_{side}_{joint}_joint"
            act = next(
                a
                for a in range(model.nu)
                if model.joint(model.actuator_trnid[a, 0]).name == name
            )
            assert model.actuator_ctrlrange[act, 1] == pytest.approx(limit, abs=0.05)
    assert share / 100 == pytest.approx(ACTUATION_SHARE)
    assert cap == HAND_CONTACT.max_normal_force
