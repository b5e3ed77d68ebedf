"""How long the balance lasts: the holding table of the README ("Balance that lasts").

Headless and unpaced (real MuJoCo, Pinocchio, piqp): each case runs for ``--hold``
simulated seconds or until TALOS falls, and reports when the state first said
what gives way (``health.alerts``, server/sim/balance_health.py).

* steady hand forces, standing: the largest force held for ``--hold`` s, per
  direction, on one hand and split over both, in ``giwc`` and ``com_compliance``
  (bisection at ``--resolution`` N);
* torso pushes at the link origin and at an offset point, and the hand pulls the
  lessons name, for ``--case-hold`` simulated seconds;
* every scenario left running ``--after`` s after its script ends;
* contact_switching, then the left foot alone, then the right hand onto the wall.

    python -m benchmarks bench_holds [--hold 60] [--case-hold 120] [--quick]
                                     [--gains JSON] [--actuation]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

from server.robot.model_loading import load_models
from server.scenarios.loading import load_scenario, scenario_names
from server.sim.loop import Simulation

DIRECTIONS = {
    "+x (forward)": (1.0, 0.0, 0.0),
    "−x (backward)": (-1.0, 0.0, 0.0),
    "+y (left)": (0.0, 1.0, 0.0),
    "−y (right)": (0.0, -1.0, 0.0),
    "+z (up)": (0.0, 0.0, 1.0),
    "−z (down)": (0.0, 0.0, -1.0),
}


NOSLIP: list[int | None] = [None]
"""``--noslip``: MuJoCo's noslip iterations for every run (None: the scene's)."""
ACTUATION = [False]
"""``--actuation``: every run with the actuation-aware contact sets (issue 13)."""
GAINS: dict[str, float] = {}
"""``--gains``: controller gains changed for every run (e.g. the measured-wrench
law and the yield: ``{"measured_interaction": 1, "arm_yield_force": 100}``)."""


def new_sim(scenario: str = "standing", mode: str | None = None) -> Simulation:
    spec = load_scenario(scenario)
    models = load_models(spec.variant, spec.objects)
    if NOSLIP[0] is not None:
        models.mj_model.opt.noslip_iterations = NOSLIP[0]
    sim = Simulation(models, 0.0, spec)
    if mode is not None or GAINS or ACTUATION[0]:
        sim.configure_controller(mode, dict(GAINS), ACTUATION[0] or None)
    return sim


def run(sim: Simulation, until: float) -> tuple[float | None, float | None]:
    """Step to ``until`` [s]: (fall time or None, first alert time or None)."""
    first_alert = None
    while sim.data.time < until - 1e-9:
        sim.step(500)
        snap = sim.snapshot
        if first_alert is None and snap.health.alerts:
            first_alert = snap.time
        if snap.status == "fallen":
            return snap.time, first_alert
    return None, first_alert


def holds_hand_force(
    mode: str, hands: tuple[str, ...], direction: tuple, force: float, hold: float
) -> bool:
    sim = new_sim(mode=mode)
    sim.step(300)
    share = force / len(hands)
    for hand in hands:
        sim.add_force(hand, tuple(share * c for c in direction), source=hand)
    fell, _ = run(sim, 0.3 + hold)
    return fell is None


def largest_held(test: Callable[[float], bool], top: float, step: float) -> float:
    """The largest force in [0, top] for which ``test`` holds (bisection)."""
    lo, hi = 0.0, top
    if test(top):
        return top
    while hi - lo > step:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if test(mid) else (lo, mid)
    return lo


def hand_table(args: argparse.Namespace) -> list[str]:
    rows = []
    modes = ("giwc",) if args.quick else ("giwc", "com_compliance")
    directions = list(DIRECTIONS.items())[: 2 if args.quick else None]
    for label, hands in (("one hand", ("right_hand",)), ("both hands", None)):
        hands = hands or ("left_hand", "right_hand")
        for name, direction in directions:
            cells = []
            for mode in modes:
                held = largest_held(
                    lambda f, m=mode, d=direction, h=hands: holds_hand_force(
                        m, h, d, f, args.hold
                    ),
                    args.top,
                    args.resolution,
                )
                cells.append(f"{held:.0f} N")
            rows.append(f"| {label}, {name} | " + " | ".join(cells) + " |")
    return rows


def event_row(label: str, sim: Simulation, until: float) -> str:
    t0 = time.monotonic()
    fell, alert = run(sim, until)
    verdict = f"held {until:.0f} s" if fell is None else f"**fell at {fell:.1f} s**"
    warned = "—" if alert is None else f"{alert:.1f} s"
    return f"| {label} | {verdict} | {warned} | {time.monotonic() - t0:.0f} s |"


def case_rows(args: argparse.Namespace) -> list[str]:
    rows = []
    for label, force, point, ramp in (
        ("torso −30 N (x) at the link origin", (-30.0, 0.0, 0.0), None, 0.0),
        ("torso +50 N (y) at the link origin", (0.0, 50.0, 0.0), None, 0.0),
        ("torso 37 N (y) 0.2 m off the origin", (0.0, 37.0, 0.0), (0.2, 0, 0), 0.0),
        ("right hand −60 N (x)", (-60.0, 0.0, 0.0), None, 0.0),
        ("right hand −80 N (x)", (-80.0, 0.0, 0.0), None, 0.0),
        ("right hand −100 N (x)", (-100.0, 0.0, 0.0), None, 0.0),
        ("right hand −100 N (x), ramped over 10 s", (-100.0, 0.0, 0.0), None, 10.0),
    ):
        sim = new_sim()
        sim.step(300)
        body = "right_hand" if "hand" in label else "torso"
        sim.add_force(body, force, point, source="bench", ramp=ramp)
        rows.append(event_row(label, sim, args.case_hold))
    names = ["table_push"] if args.quick else scenario_names()
    for name in names:
        sim = new_sim(name)
        until = load_scenario(name).duration + args.after
        rows.append(
            event_row(f"{name}, {args.after:.0f} s after its script", sim, until)
        )
    sim = new_sim("contact_switching")
    run(sim, 30.0)
    sim.start_contact_switch(["left_foot"])
    run(sim, 40.0)
    sim.move_end_effector("right_hand", (0.13, -0.625, 0.80), 2.0)
    until = 42.0 + args.case_hold  # the hand's move takes 2 s
    rows.append(
        event_row("contact_switching → left foot → hand onto the wall", sim, until)
    )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_holds", description=__doc__)
    parser.add_argument(
        "--hold", type=float, default=60.0, help="[s] per hand force (the table)"
    )
    parser.add_argument(
        "--case-hold", type=float, default=120.0, help="[s] per push case"
    )
    parser.add_argument("--after", type=float, default=120.0, help="[s] after scripts")
    parser.add_argument("--top", type=float, default=200.0, help="[N] largest tried")
    parser.add_argument("--resolution", type=float, default=20.0, help="[N]")
    parser.add_argument("--quick", action="store_true", help="a few rows only")
    parser.add_argument("--only", choices=("hands", "cases"), default=None)
    parser.add_argument(
        "--noslip", type=int, default=None, help="MuJoCo noslip iterations (compare)"
    )
    parser.add_argument(
        "--gains", type=json.loads, default={}, help="controller gains, JSON object"
    )
    parser.add_argument(
        "--actuation", action="store_true", help="actuation-aware contact sets"
    )
    args = parser.parse_args()
    NOSLIP[0] = args.noslip
    ACTUATION[0] = args.actuation
    GAINS.update(args.gains)
    start = time.monotonic()
    if args.only != "hands":
        print("| case (giwc) | result | first alert | wall time |")
        print("|---|---|---|---|")
        for row in case_rows(args):
            print(row, flush=True)
    if args.only != "cases":
        modes = "giwc" if args.quick else "giwc | com_compliance"
        print(f"\n| largest steady force held {args.hold:.0f} s | {modes} |")
        print("|---|---|" + ("" if args.quick else "---|"))
        for row in hand_table(args):
            print(row, flush=True)
    print(f"\n({time.monotonic() - start:.0f} s in total)")


if __name__ == "__main__":
    main()
