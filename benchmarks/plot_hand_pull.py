"""Plot one run of a steady pull on the right hand (docs/holds/): the soles' yaw and
CoP, the QP's status, the arm's joints at their limits, the hand's path and the
force the balancing law counts, at 50 Hz, headless and unpaced.

    python -m benchmarks.plot_hand_pull [--force -100] [--ramp 0] [--hold 20] OUT.png

Run from an older checkout (``PYTHONPATH=<checkout>``) to plot its controller on
the same case.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.bench_holds import new_sim  # noqa: E402


def yaw_deg(rot: np.ndarray) -> float:
    return math.degrees(math.atan2(rot[1, 0], rot[0, 0]))


def main() -> None:
    parser = argparse.ArgumentParser(prog="plot_hand_pull", description=__doc__)
    parser.add_argument("out")
    parser.add_argument("--force", type=float, default=-100.0, help="[N] along x")
    parser.add_argument("--ramp", type=float, default=0.0, help="[s]")
    parser.add_argument("--hold", type=float, default=20.0, help="[s]")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    sim = new_sim()
    sim.step(300)
    ctrl, mon = sim.balance_controller, sim.monitor
    feet = ("left_foot", "right_foot")
    yaw0 = {f: yaw_deg(ctrl.dyn.frame_rotation(f)) for f in feet}
    at_limit = ctrl.effort_limits * (1.0 - 1e-9)  # as the controller counts them
    hand_row = ctrl.interacting.index("right_hand")
    sim.add_force("right_hand", (args.force, 0.0, 0.0), source="plot", ramp=args.ramp)
    log: dict[str, list[float]] = defaultdict(list)
    fell = None
    hand = np.zeros(6)
    while sim.data.time < args.hold:
        sim.step(20)
        log["t"].append(sim.data.time)
        wrenches = mon.foot_wrenches()
        for f in feet:
            rot = ctrl.dyn.frame_rotation(f)
            force, moment = rot.T @ wrenches[f][:3], rot.T @ wrenches[f][3:]
            cop_x = -moment[1] / force[2] if force[2] > 20.0 else math.nan
            log[f"{f} yaw"].append(yaw_deg(rot) - yaw0[f])
            log[f"{f} cop"].append(cop_x / ctrl.ee[f].half_extents[0])
        mon.external_wrench("right_hand", hand)
        log["relaxed"].append(ctrl.last_qp_status == "relaxed")
        log["at limit"].append(float((np.abs(ctrl.tau) >= at_limit).sum()))
        x, _, z = ctrl.dyn.frame_position("right_hand")
        log["hand x"].append(x)
        log["hand z"].append(z)
        log["measured"].append(hand[0])
        log["law"].append(ctrl.compliances.law_wrenches[hand_row, 0])
        log["com x"].append(ctrl.dyn.com[0])
        if sim.snapshot.status == "fallen":
            fell = sim.data.time
            break
    t = np.array(log["t"])
    fig, ax = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    ax[0].plot(t, log["left_foot yaw"], label="left sole yaw")
    ax[0].plot(t, log["right_foot yaw"], label="right sole yaw")
    ax[0].set_ylabel("[deg]")
    ax[1].plot(t, log["left_foot cop"], label="left CoP x / half-length")
    ax[1].plot(t, log["right_foot cop"], label="right CoP x / half-length")
    ax[1].axhline(-1.0, color="k", lw=0.8, ls="--", label="heel edge")
    ax[1].fill_between(
        t, -1.2, 1.2, where=log["relaxed"], color="r", alpha=0.12, label="QP relaxed"
    )
    ax[1].set_ylim(-1.2, 1.2)
    ax[2].plot(t, log["measured"], label="measured x force on the hand [N]")
    ax[2].plot(t, log["law"], label="F_int x the law counts [N]")
    ax[2].plot(t, 10 * np.array(log["at limit"]), label="joints at their limits (×10)")
    ax[3].plot(t, log["hand x"], label="hand x [m]")
    ax[3].plot(t, log["hand z"], label="hand z [m]")
    ax[3].plot(t, log["com x"], label="CoM x [m]")
    ax[3].set_xlabel("simulated time [s]")
    for x in ax:
        x.grid(alpha=0.3)
        x.legend(loc="best", fontsize=8)
        if fell is not None:
            x.axvline(fell, color="r", lw=1.2)
    end = f"fell at {fell:.1f} s" if fell is not None else f"standing at {t[-1]:.0f} s"
    ax[0].set_title(
        f"{args.title} right hand {args.force:+.0f} N (x), ramp {args.ramp:g} s: {end}"
    )
    fig.tight_layout()
    fig.savefig(args.out, dpi=80)
    print(args.out, end)


if __name__ == "__main__":
    main()
