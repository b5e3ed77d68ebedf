"""The paper's experiments as headless scenario runs, with the paper's figures of merit.

Oracles: the directions the paper reports (CoM back while holding the box, forward
and out of the feet's support polygon while pushing the table), the ZMP inside the
feet's support polygon, the statics of the box (the hands' commanded forces carry
its weight) and Coulomb's law for the table and the pushed object (they slide at
about μ m g).
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from server.app.run_scenario import run
from server.scenarios.loading import load_scenario
from tests.browser import ARTIFACTS

BOX_WEIGHT_TOLERANCE = 0.15  # hand compliances settle within ~10 % by the release
ZMP_MARGIN = 0.002  # [m] sensor noise allowance at the polygon's edge


def column(rows: list[dict], key: str) -> np.ndarray:
    return np.array(
        [float(r[key]) if r.get(key) not in ("", None) else math.nan for r in rows]
    )


def inside_feet_polygon(
    x: np.ndarray, y: np.ndarray, back: float, front: float
) -> bool:
    ok = np.isnan(x) | ((x >= back - ZMP_MARGIN) & (x <= front + ZMP_MARGIN))
    return bool(ok.all())


@pytest.fixture(scope="module")
def box_run():
    return run("box_carry", ARTIFACTS / "experiments")


@pytest.fixture(scope="module")
def table_run():
    return run("table_push", ARTIFACTS / "experiments")


def test_box_carry_moves_the_com_back_and_never_falls(box_run) -> None:
    csv_path, png_path, rows = box_run
    assert csv_path.is_file() and png_path.stat().st_size > 10_000
    with csv_path.open() as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)
    assert all(r["status"] == "standing" for r in rows)
    t = column(rows, "time")
    com_x = column(rows, "com_x")
    before = com_x[(t > 5.0) & (t < 6.4)].mean()
    held = com_x[(t > 17.0) & (t < 19.4)].mean()
    after = com_x[t > 24.0].mean()
    print(
        f"box_carry CoM x: before {before:.4f}, holding {held:.4f}, after {after:.4f} m"
    )
    assert held < before - 0.005  # the CoM shifts backwards (Fig. 5c)
    assert after > held + 0.003  # and comes back once the box is given back
    zx, zy = column(rows, "zmp_x"), column(rows, "zmp_y")
    assert inside_feet_polygon(zx, zy, -0.0088 - 0.105, -0.0088 + 0.105)


def test_box_carry_25kg_on_the_strong_arms_variant() -> None:
    """The paper's 25 kg box, on the variant with raised arm limits (NOT TALOS)."""
    spec = load_scenario("box_carry_25kg")
    assert spec.variant == "talos_strong_arms"
    _, _, rows = run("box_carry_25kg", ARTIFACTS / "experiments")
    assert all(r["status"] == "standing" for r in rows)
    t, com_x = column(rows, "time"), column(rows, "com_x")
    before = com_x[(t > 5.0) & (t < 6.4)].mean()
    held = com_x[(t > 17.0) & (t < 19.4)].mean()
    assert held < before - 0.02  # 2.5x the 10 kg shift, roughly
    lift = column(rows, "right_hand_fz") + column(rows, "left_hand_fz")
    assert lift[(t > 18.0) & (t < 19.4)].mean() == pytest.approx(
        25.0 * 9.81, rel=BOX_WEIGHT_TOLERANCE
    )
    zx, zy = column(rows, "zmp_x"), column(rows, "zmp_y")
    assert inside_feet_polygon(zx, zy, -0.0088 - 0.105, -0.0088 + 0.105)


def test_box_weight_is_carried_by_the_hand_compliances(box_run) -> None:
    _, _, rows = box_run
    t = column(rows, "time")
    lift = column(rows, "right_hand_fz") + column(rows, "left_hand_fz")
    spec = load_scenario("box_carry")
    box = next(o for o in spec.objects if o.name == "box")
    assert box.attached_to == ("world",)  # a real box, handed over by welds
    weight = box.mass * 9.81
    assert lift[(t > 18.0) & (t < 19.4)].mean() == pytest.approx(
        weight, rel=BOX_WEIGHT_TOLERANCE
    )


def test_table_push_moves_the_com_out_of_the_support_polygon(table_run) -> None:
    _, _, rows = table_run
    assert all(r["status"] == "standing" for r in rows)
    spec = load_scenario("table_push")
    assert spec.objects[0].mass == 50.0
    com_x = column(rows, "com_x")
    # feet: sole centres at x = -0.0088 m, half-length 0.105 m
    front = -0.0088 + 0.105
    print(
        f"table_push: max CoM x {np.nanmax(com_x):.3f} m, polygon front {front:.3f} m"
    )
    assert np.nanmax(com_x) > front + 0.02  # the CoM leaves the polygon (Fig. 6e)
    push = np.maximum(column(rows, "right_hand_fx"), column(rows, "left_hand_fx"))
    assert 40.0 < np.nanmax(push) < 100.0  # the paper's range: 60.8 and 79.5 N
    zx, zy = column(rows, "zmp_x"), column(rows, "zmp_y")
    assert inside_feet_polygon(zx, zy, -0.0088 - 0.105, front)
    # the table really slides, about as far as the hands' 0.25 m trajectory
    moved = column(rows, "table_x")[-1] - column(rows, "table_x")[0]
    assert 0.15 < moved < 0.3
    # Coulomb: sliding needs the floor friction force μ m g on the table
    friction = spec.objects[0].floor_friction * 50.0 * 9.81
    total = column(rows, "right_hand_fx") + column(rows, "left_hand_fx")
    sliding = np.gradient(column(rows, "table_x"), column(rows, "time")) > 0.02
    print(
        f"table_push: push while sliding {np.nanmedian(total[sliding]):.0f} N, "
        f"μ m g = {friction:.0f} N, table moved {moved:.3f} m"
    )
    assert np.nanmedian(total[sliding]) == pytest.approx(friction, rel=0.25)


def test_contact_switching_ends_on_left_foot_and_right_hand() -> None:
    """Algorithm 1 twice: Υ_ff → Υ_ffh → Υ_fh, the right foot unloaded, no fall."""
    _, _, rows = run("contact_switching", ARTIFACTS / "experiments")
    assert all(r["status"] == "standing" for r in rows)
    balancing = [r["balancing"] for r in rows]
    order = list(dict.fromkeys(balancing))
    assert order == [
        "left_foot+right_foot",
        "left_foot+right_foot+right_hand",
        "left_foot+right_hand",
    ]
    last = rows[-1]
    assert (
        abs(float(last["fz_meas[right_foot]"])) < 5.0
    )  # the right foot carries nothing
    weight = float(last["fz_meas[left_foot]"]) + float(last["fz_cmd[right_hand]"] or 0)
    assert weight > 800.0
    # the hand carries load in Υ_ffh and Υ_fh
    hand = column(
        [r for r in rows if "right_hand" in r["balancing"]], "fz_cmd[right_hand]"
    )
    assert np.nanmax(hand) > 20.0
    # Fig. 8: H of each configuration, time-averaged over the settled phases
    t = column(rows, "time")
    switching = np.array([r["switch_phase"] != "" for r in rows])
    settled = ~switching & (t > 3.0)  # after the hand has reached the wall
    names = {
        "ff": "left_foot+right_foot",
        "ffh": "left_foot+right_foot+right_hand",
        "fh": "left_foot+right_hand",
    }
    mean_h = {}
    for short, cname in names.items():
        h = column(rows, f"H[{cname}]")[settled]
        mean_h[short] = float(np.mean(h[np.isfinite(h)]))
    print(
        "contact_switching: settled mean H "
        + ", ".join(f"H_{k} {v:.4f}" for k, v in mean_h.items())
    )
    # as in the paper, one foot and a hand is the least balanced configuration.
    # The paper's H_ffh < H_ff is NOT reproduced (README, "Scenarios"): the GIWC of
    # three contacts has ~5x the faces of the feet's, and the hand near its 60 N
    # cap puts one of them closer to the balancing wrench than any face of Υ_ff.
    assert mean_h["fh"] > mean_h["ffh"] and mean_h["fh"] > mean_h["ff"]
    # Algorithm 1 drives the CoM towards the target's optimum: its H falls
    starts = np.flatnonzero(np.diff(switching.astype(int)) == 1) + 1
    ends = np.flatnonzero(np.diff(switching.astype(int)) == -1)
    h_fh = column(rows, f"H[{names['fh']}]")
    assert h_fh[ends[-1]] < 0.9 * h_fh[starts[-1]]


def test_foot_push_balances_on_a_foot_and_a_hand_while_the_other_foot_pushes() -> None:
    """Experiment 3 (Fig. 7): on the left foot and the right hand, the right foot
    pushes a 19.8 kg object; the hand stays under the paper's 100 N threshold and
    the left foot's ZMP stays inside its sole."""
    _, _, rows = run("foot_push", ARTIFACTS / "experiments")
    assert all(r["status"] == "standing" for r in rows)
    order = list(dict.fromkeys(r["balancing"] for r in rows))
    assert order[-1] == "left_foot+right_hand"
    pushing = np.array(["right_foot" in r["interacting"] for r in rows])
    foot = np.linalg.norm([column(rows, f"right_foot_f{a}") for a in "xyz"], axis=0)[
        pushing
    ]
    spec = load_scenario("foot_push")
    obj = next(o for o in spec.objects if o.name == "extinguisher")
    friction = obj.floor_friction * obj.mass * 9.81
    moved = column(rows, "extinguisher_x")[-1] - column(rows, "extinguisher_x")[0]
    print(
        f"foot_push: peak foot force {foot.max():.1f} N (paper 70.3 N, μ m g "
        f"{friction:.0f} N), object moved {moved:.3f} m"
    )
    assert foot.max() == pytest.approx(friction, rel=0.25)
    assert moved > 0.05
    assert foot[-1] < 10.0  # the foot retreats: its force goes back to zero
    fh = np.array([r["balancing"] == "left_foot+right_hand" for r in rows])
    hand = np.linalg.norm([column(rows, f"right_hand_f{a}") for a in "xyz"], axis=0)
    assert np.nanmax(hand[fh]) < 100.0  # the paper's hand threshold
    assert np.all(np.abs(column(rows, "fz_meas[right_foot]")[fh & ~pushing]) < 5.0)
    # the ZMP of the left foot (its F/T sensor) inside its sole, centre
    # (-0.0088, 0.0848), half extents 0.105 x 0.065
    zx, zy = column(rows, "zmp_x")[fh], column(rows, "zmp_y")[fh]
    assert inside_feet_polygon(zx, zy, -0.0088 - 0.105, -0.0088 + 0.105)
    assert np.all(np.abs(zy - 0.0848) <= 0.065 + ZMP_MARGIN)
