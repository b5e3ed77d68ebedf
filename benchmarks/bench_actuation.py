"""The actuation-aware contact sets against the paper's, side by side (issue 13).

Headless, unpaced, stock TALOS (real MuJoCo, Pinocchio, piqp). For each setting
of ``actuation_aware`` (off: eq. 6 alone, the supporting hand capped at 60 N; on:
each contact's set intersected with its limb's, server/stability/actuation.py):

* ``contact_switching`` run for ``--seconds``: the time-averaged H of each
  balancing configuration it passes through, the supporting hand's load and cap
  and its arm's torque ratio on Υ_fh (left foot + right hand), whether it fell;
* the box of ``box_carry`` at ``--boxes`` kg, run to the scenario's end: held or
  fell;
* the controller's tick cost (median ``tick_us`` and ``qp_us`` over the run).

    python -m benchmarks bench_actuation [--seconds 60] [--boxes 10,12]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path

from server.robot.model_loading import load_models
from server.scenarios.loading import load_scenario
from server.sim.loop import Simulation

SETTINGS = (("off", False), ("on", True))


def new_sim(scenario: str, actuation: bool, box_kg: float | None = None) -> Simulation:
    spec = load_scenario(scenario)
    if box_kg is not None:
        objects = tuple(
            replace(o, mass=box_kg) if o.name == "box" else o for o in spec.objects
        )
        spec = replace(spec, objects=objects)
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    sim.step(300)
    sim.configure_controller(None, {}, actuation)
    return sim


def switching_run(actuation: bool, seconds: float) -> dict:
    sim = new_sim("contact_switching", actuation)
    ctrl = sim.balance_controller
    h_by_config: dict[str, list[float]] = {}
    ticks, qps, hand = [], [], []
    fell = None
    while sim.data.time < seconds:
        sim.step(50)
        d = ctrl.diagnostics()
        if sim.snapshot.status == "fallen":
            fell = sim.data.time
            break
        ticks.append(d.tick_us)
        qps.append(d.qp_us)
        if d.switch is None and d.potential is not None and math.isfinite(d.potential):
            key = "+".join(d.balancing or ())
            h_by_config.setdefault(key, []).append(d.potential)
        if d.balancing == ("left_foot", "right_hand") and d.switch is None:
            wrench = (d.contact_wrenches or {}).get("right_hand")
            cap = (d.normal_force_caps or {}).get("right_hand")
            ratio = (d.limb_torque_ratios or {}).get("right_hand")
            normal = next(c for c in ctrl.contacts if c.name == "right_hand").normal
            if wrench is not None:
                load = sum(w * n for w, n in zip(wrench[:3], normal, strict=True))
                hand.append((load, cap, ratio))
    return {
        "fell": fell,
        "h": {k: statistics.fmean(v) for k, v in h_by_config.items()},
        "tick_us": statistics.median(ticks),
        "qp_us": statistics.median(qps),
        "hand": hand,
        "rebuilds": ctrl.actuation_rebuilds,
    }


def box_run(actuation: bool, kg: float) -> str:
    sim = new_sim("box_carry", actuation, kg)
    end = load_scenario("box_carry").duration
    while sim.data.time < end:
        sim.step(500)
        if sim.snapshot.status == "fallen":
            return f"fell at {sim.data.time:.1f} s"
    return "held"


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_actuation", description=__doc__)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--boxes", default="10,12", help="box masses [kg], commas")
    args = parser.parse_args()
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores")
    start = time.monotonic()
    runs = {label: switching_run(on, args.seconds) for label, on in SETTINGS}
    print(f"\ncontact_switching, {args.seconds:.0f} s | off | on")
    print("|---|---|---|")
    configs = sorted({k for r in runs.values() for k in r["h"]})
    for key in configs:
        cells = [f"{r['h'][key]:.3f}" if key in r["h"] else "—" for r in runs.values()]
        print(f"| mean H on {key} | " + " | ".join(cells) + " |")
    cells = []
    for r in runs.values():
        if not r["hand"]:
            cells.append("—")
            continue
        load = statistics.fmean(x[0] for x in r["hand"])
        cap = statistics.fmean(x[1] for x in r["hand"] if x[1] is not None)
        ratio = max(x[2] for x in r["hand"] if x[2] is not None)
        cells.append(f"{load:.1f} N (cap {cap:.1f} N), arm at {ratio:.2f}")
    print(
        "| hand on the wall (Υ_fh): load, cap, max arm τ/τ_max | " + " | ".join(cells)
    )
    print(
        "| fell | "
        + " | ".join(
            "no" if r["fell"] is None else f"{r['fell']:.1f} s" for r in runs.values()
        )
        + " |"
    )
    print(
        "| median tick / QP [µs] | "
        + " | ".join(f"{r['tick_us']:.0f} / {r['qp_us']:.0f}" for r in runs.values())
        + " |"
    )
    print(
        "| set rebuilds | "
        + " | ".join(str(r["rebuilds"]) for r in runs.values())
        + " |"
    )
    for kg in (float(x) for x in args.boxes.split(",") if x):
        cells = [box_run(on, kg) for _, on in SETTINGS]
        print(f"| box_carry, {kg:g} kg | " + " | ".join(cells) + " |")
    print(f"\n({time.monotonic() - start:.0f} s in total)")


if __name__ == "__main__":
    main()
