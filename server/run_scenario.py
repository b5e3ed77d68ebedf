"""Headless scenario runner: ``python -m server.run_scenario NAME --out DIR``.

Runs a scenario as fast as possible and writes ``DIR/NAME.csv`` (all signals at
100 Hz) and ``DIR/NAME.png``, laid out like the paper's Fig. 5–8: (a) right hand and
(b) left hand commanded compliance forces, (c) CoM x/y, (d) ZMP x/y (measured, from
the foot force/torque sensors), (e) CoM and ZMP over the support polygon of the
feet, and for contact switching the potential H of every candidate configuration.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import sys
from pathlib import Path

import numpy as np

from server.model_loading import load_models
from server.scenario_loading import load_scenario, scenario_names
from server.simulation import Simulation
from server.snapshot import StateSnapshot
from server.support_areas import support_polygon

SAMPLE_PERIOD = 0.01
"""Recording period [s]."""
HANDS = ("right_hand", "left_hand")


def measured_zmp(
    snap: StateSnapshot, sole_positions: dict[str, np.ndarray]
) -> tuple[float, float]:
    """ZMP on the ground from the feet's wrenches: p = Σ (p_k f_z,k − …) / Σ f_z.

    For ground wrenches (f, τ) at sole points p_k (z = 0), the ZMP is where the
    total moment has no horizontal part: x = Σ(p_x f_z − τ_y) / Σ f_z,
    y = Σ(p_y f_z + τ_x) / Σ f_z.
    """
    fz = num_x = num_y = 0.0
    for foot, w in snap.foot_wrenches.items():
        p = sole_positions[foot]
        fz += w[2]
        num_x += p[0] * w[2] - w[4] - p[2] * w[0]
        num_y += p[1] * w[2] + w[3] - p[2] * w[1]
    if fz < 1.0:
        return math.nan, math.nan
    return num_x / fz, num_y / fz


def run(name: str, out: Path, mode: str | None = None) -> tuple[Path, Path, list[dict]]:
    """Run scenario ``name`` headless; return the CSV path, PNG path and the rows."""
    spec = load_scenario(name)
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    if mode is not None:
        sim.balance_controller.set_mode(mode)
    steps = max(1, round(SAMPLE_PERIOD / sim.dt))
    feet_polygon = support_polygon(sim.balance_controller.make_contacts(sim.feet))
    rows: list[dict] = []
    while sim.data.time < spec.duration - 1e-9:
        sim.step(steps)
        snap = sim.snapshot
        ctrl = snap.controller
        soles = {f: sim.dynamics.frame_position(f).copy() for f in sim.feet}
        zmp = measured_zmp(snap, soles)
        row = {
            "time": snap.time,
            "status": snap.status,
            "com_x": snap.com[0],
            "com_y": snap.com[1],
            "com_z": snap.com[2],
            "zmp_x": zmp[0],
            "zmp_y": zmp[1],
            "potential": ctrl.get("potential", math.nan),
            "margin": ctrl.get("margin", math.nan),
            "qp_status": ctrl.get("qp_status", ""),
            "balancing": "+".join(ctrl.get("balancing", [])),
            "switch_phase": (ctrl.get("switch") or {}).get("phase", ""),
        }
        for hand in HANDS:
            # the force the hand exerts on the environment: the compliance's F_cmd =
            # −F_int while it interacts, −(its QP contact wrench) while it balances
            w = ctrl.get("interaction_wrenches", {}).get(hand)
            if w is None:
                w = ctrl.get("contact_wrenches", {}).get(hand)
            for axis, k in zip("xyz", range(3), strict=True):
                row[f"{hand}_f{axis}"] = -w[k] if w is not None else math.nan
        for cname, w in ctrl.get("contact_wrenches", {}).items():
            row[f"fz_cmd[{cname}]"] = w[2]
        for foot, w in snap.foot_wrenches.items():
            row[f"fz_meas[{foot}]"] = w[2]
        for cname, value in ctrl.get("candidate_potentials", {}).items():
            row[f"H[{cname}]"] = value
        rows.append(row)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"{name}.csv"
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys, restval="")
        writer.writeheader()
        writer.writerows(rows)
    png_path = out / f"{name}.png"
    plot(name, spec.description, rows, feet_polygon, png_path)
    return csv_path, png_path, rows


def plot(
    name: str, description: str, rows: list[dict], polygon: np.ndarray, path: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["time"] for r in rows])
    col = lambda k: np.array([float(r.get(k, math.nan) or math.nan) for r in rows])  # noqa: E731
    h_keys = sorted({k for r in rows for k in r if k.startswith("H[")})
    panels = 6 if h_keys else 5
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    axes = axes.ravel()
    for ax, hand, label in (
        (axes[0], "right_hand", "(a) right hand"),
        (axes[1], "left_hand", "(b) left hand"),
    ):
        for axis in "xyz":
            ax.plot(t, col(f"{hand}_f{axis}"), label=f"F{axis}")
        ax.set_title(f"{label}: commanded force on the environment")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("[N]")
        ax.legend(loc="best", fontsize=8)
    axes[2].plot(t, col("com_x"), label="x")
    axes[2].plot(t, col("com_y"), label="y")
    axes[2].set_title("(c) CoM position")
    axes[3].plot(t, col("zmp_x"), label="x")
    axes[3].plot(t, col("zmp_y"), label="y")
    axes[3].set_title("(d) ZMP position (foot F/T sensors)")
    for ax in axes[2:4]:
        ax.set_xlabel("t [s]")
        ax.set_ylabel("[m]")
        ax.legend(loc="best", fontsize=8)
    ax = axes[4]
    if len(polygon):
        closed = np.vstack([polygon, polygon[:1]])
        ax.fill(
            closed[:, 0], closed[:, 1], color="0.85", label="support polygon (feet)"
        )
    ax.plot(col("com_x"), col("com_y"), label="CoM")
    ax.plot(col("zmp_x"), col("zmp_y"), ".", ms=2, label="ZMP")
    ax.set_aspect("equal")
    ax.set_title("(e) CoM and ZMP over the support polygon")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    ax = axes[5]
    if h_keys:
        for k in h_keys:
            ax.plot(t, col(k), label=k[2:-1])
        ax.set_title("H of each contact configuration")
        ax.set_yscale("log")
        ax.legend(loc="best", fontsize=7)
    else:
        ax.plot(t, col("potential"))
        ax.set_title("H of the active configuration")
    ax.set_xlabel("t [s]")
    del panels
    fig.suptitle(f"{name}: {description}", fontsize=9, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m server.run_scenario", description=__doc__.split("\n")[0]
    )
    parser.add_argument("name", choices=scenario_names())
    parser.add_argument(
        "--out", type=Path, default=Path("out"), help="output folder (default out/)"
    )
    parser.add_argument(
        "--mode",
        choices=["giwc", "com_compliance"],
        default=None,
        help="override the controller mode",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    csv_path, png_path, rows = run(args.name, args.out, args.mode)
    final = rows[-1]["status"] if rows else "?"
    print(
        f"{args.name}: {len(rows)} samples, final status {final}; "
        f"wrote {csv_path} and {png_path}"
    )
    return 0 if final == "standing" else 1


if __name__ == "__main__":
    sys.exit(main())
