"""Headless scenario runner: ``python -m server.app.run_scenario NAME --out DIR``.

Runs a scenario as fast as possible and writes ``DIR/NAME.csv`` (all signals at
100 Hz) and ``DIR/NAME.png``, laid out like the paper's Fig. 5–8: (a) right hand and
(b) left hand commanded compliance forces, (c) CoM x/y, (d) ZMP x/y (measured, from
the force/torque sensors of the balancing feet), (e) CoM and ZMP over the support
polygon of the feet, and for contact switching the potential H of every candidate
configuration. When a foot interacts (``foot_push``, Fig. 7), panel (a) shows that
foot's commanded force, (b) the right hand's, and (e) the balancing foot's polygon
with the static-equilibrium CoM area (orange) at the moment of the largest foot
force.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from server.robot.config import load_robot_config
from server.robot.model_loading import load_models
from server.scenarios.loading import load_scenario, scenario_names
from server.sim.loop import Simulation
from server.sim.values import StateSnapshot
from server.stability.support_areas import static_com_polygon, support_polygon
from server.stability.wrenches import zmp_of_wrenches

if TYPE_CHECKING:  # matplotlib is imported only when a figure is drawn
    from matplotlib.axes import Axes

SAMPLE_PERIOD = 0.01
"""Recording period [s]."""
END_EFFECTORS = tuple(ee.name for ee in load_robot_config().end_effectors)


def measured_zmp(
    snap: StateSnapshot, sole_positions: dict[str, np.ndarray]
) -> tuple[float, float]:
    """ZMP on the ground (z = 0) from the feet's wrenches at their soles (the one
    ZMP of server/stability/wrenches.py); NaN when the feet carry < 1 N."""
    zmp = zmp_of_wrenches(
        ((p, snap.foot_wrenches[foot]) for foot, p in sole_positions.items()),
        0.0,
        min_normal_force=1.0,
    )
    return (math.nan, math.nan) if zmp is None else (float(zmp[0]), float(zmp[1]))


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else value


def run(name: str, out: Path, mode: str | None = None) -> tuple[Path, Path, list[dict]]:
    """Run scenario ``name`` headless; return the CSV path, PNG path and the rows."""
    spec = load_scenario(name)
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    if mode is not None:
        sim.balance_controller.set_mode(mode)
    steps = max(1, round(SAMPLE_PERIOD / sim.dt))
    areas = {"polygon": support_polygon(sim.balance_controller.make_contacts(sim.feet))}
    largest_foot_force = 0.0
    movable = {o.name: sim.model.body(o.name).id for o in spec.objects if not o.fixed}
    rows: list[dict] = []
    while sim.data.time < spec.duration - 1e-9:
        sim.step(steps)
        rows.append(_row(sim, movable))
        largest_foot_force = _track_largest_foot_push(sim, areas, largest_foot_force)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"{name}.csv"
    _write_csv(rows, csv_path)
    png_path = out / f"{name}.png"
    plot(name, spec.description, rows, areas, png_path)
    return csv_path, png_path, rows


def _row(sim: Simulation, movable: dict[str, int]) -> dict:
    """One CSV row of the current snapshot (``movable``: object name -> body id)."""
    snap = sim.snapshot
    ctrl = snap.controller
    # the ZMP of the balancing feet only: a foot that pushes an object measures
    # that push, which is no ground reaction (as in the paper's Fig. 7e)
    soles = {
        f: sim.dynamics.frame_position(f).copy()
        for f in sim.feet
        if f in (ctrl.balancing or sim.feet)
    }
    zmp = measured_zmp(snap, soles)
    row = {
        "time": snap.time,
        "status": snap.status,
        "com_x": snap.com[0],
        "com_y": snap.com[1],
        "com_z": snap.com[2],
        "zmp_x": zmp[0],
        "zmp_y": zmp[1],
        "potential": _or_nan(ctrl.potential),
        "margin": _or_nan(ctrl.margin),
        "qp_status": ctrl.qp_status or "",
        "balancing": "+".join(ctrl.balancing or ()),
        "switch_phase": ctrl.switch.phase if ctrl.switch else "",
    }
    row["interacting"] = "+".join(ctrl.interacting or ())
    for obj, body in movable.items():
        for axis, k in zip("xyz", range(3), strict=True):
            row[f"{obj}_{axis}"] = float(sim.data.xpos[body, k])
    for ee in END_EFFECTORS:
        # the force the end-effector exerts on the environment: the compliance's
        # F_cmd = −F_int while it interacts, −(its QP contact wrench) while it
        # balances
        w = (ctrl.interaction_wrenches or {}).get(ee)
        if w is None:
            w = (ctrl.contact_wrenches or {}).get(ee)
        for axis, k in zip("xyz", range(3), strict=True):
            row[f"{ee}_f{axis}"] = -w[k] if w is not None else math.nan
    for cname, w in (ctrl.contact_wrenches or {}).items():
        row[f"fz_cmd[{cname}]"] = w[2]
    for foot, w in snap.foot_wrenches.items():
        row[f"fz_meas[{foot}]"] = w[2]
    for cname, value in (ctrl.candidate_potentials or {}).items():
        row[f"H[{cname}]"] = value
    return row


def _track_largest_foot_push(sim: Simulation, areas: dict, largest: float) -> float:
    """At a foot push larger than ``largest`` [N], record in ``areas`` the pushing
    foot, the balancing set, its support polygon and the static-equilibrium CoM
    area of Fig. 7e; return the largest foot force so far."""
    ctrl = sim.snapshot.controller
    ctrl_obj = sim.balance_controller
    for foot in sim.feet:
        w = (ctrl.interaction_wrenches or {}).get(foot)
        force = float(np.linalg.norm(w[:3])) if w is not None else 0.0
        if force > largest:
            # the CoM area of Fig. 7e: static equilibrium under this push
            largest = force
            areas["foot"] = foot
            areas["balancing"] = "+".join(ctrl_obj.balancing)
            areas["polygon"] = support_polygon(
                ctrl_obj.make_contacts([f for f in ctrl_obj.balancing if f in sim.feet])
            )
            areas["com_area"] = static_com_polygon(ctrl_obj.potential)
    return largest


def _write_csv(rows: list[dict], path: Path) -> None:
    """All rows, the columns in order of first appearance (blank where missing)."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys, restval="")
        writer.writeheader()
        writer.writerows(rows)


Column = Callable[[str], np.ndarray]
"""A CSV column over all rows, as floats (NaN where missing or blank)."""


def plot(
    name: str, description: str, rows: list[dict], areas: dict, path: Path
) -> None:
    """The 2 × 3 figure of the run (the module docstring lists the panels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["time"] for r in rows])
    col = lambda k: np.array([float(r.get(k, math.nan) or math.nan) for r in rows])  # noqa: E731
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    axes = axes.ravel()
    _plot_end_effector_forces(axes[:2], t, col, rows, areas)
    _plot_com_and_zmp(axes[2:4], t, col)
    _plot_support(axes[4], col, rows, areas)
    _plot_potentials(axes[5], t, col, rows)
    fig.suptitle(f"{name}: {description}", fontsize=9, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_end_effector_forces(
    axes: Sequence[Axes], t: np.ndarray, col: Column, rows: list[dict], areas: dict
) -> None:
    """(a), (b): the hands' commanded forces, or the pushing foot's and the right
    hand's when a foot interacts (Fig. 7)."""
    panels_ab = [("right_hand", "(a) right hand"), ("left_hand", "(b) left hand")]
    if "foot" in areas:  # Fig. 7: the pushing foot, then the supporting hand
        foot = areas["foot"]
        panels_ab = [
            (foot, f"(a) {foot.replace('_', ' ')}"),
            ("right_hand", "(b) right hand"),
        ]
    for ax, (ee, label) in zip(axes, panels_ab, strict=True):
        forces = np.array([col(f"{ee}_f{a}") for a in "xyz"])
        if ee.endswith("_foot"):  # its compliance force only, not its ground force
            forces[:, [ee not in r.get("interacting", "") for r in rows]] = math.nan
        for axis, values in zip("xyz", forces, strict=True):
            ax.plot(t, values, label=f"F{axis}")
        ax.plot(
            t,
            np.linalg.norm(forces, axis=0),
            "k",
            lw=0.8,
            label="|F|",
        )
        ax.set_title(f"{label}: commanded force on the environment")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("[N]")
        ax.legend(loc="best", fontsize=8)


def _plot_com_and_zmp(axes: Sequence[Axes], t: np.ndarray, col: Column) -> None:
    """(c) CoM and (d) measured ZMP, x and y over time."""
    axes[0].plot(t, col("com_x"), label="x")
    axes[0].plot(t, col("com_y"), label="y")
    axes[0].set_title("(c) CoM position")
    axes[1].plot(t, col("zmp_x"), label="x")
    axes[1].plot(t, col("zmp_y"), label="y")
    axes[1].set_title("(d) ZMP position (foot F/T sensors)")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.set_ylabel("[m]")
        ax.legend(loc="best", fontsize=8)


def _plot_support(ax: Axes, col: Column, rows: list[dict], areas: dict) -> None:
    """(e) the CoM and ZMP tracks over the support polygon (and the CoM area)."""
    polygon = areas["polygon"]
    if len(polygon):
        closed = np.vstack([polygon, polygon[:1]])
        ax.fill(
            closed[:, 0], closed[:, 1], color="0.85", label="support polygon (feet)"
        )
    com_area = areas.get("com_area", np.zeros((0, 2)))
    if len(com_area):
        closed = np.vstack([com_area, com_area[:1]])
        ax.fill(
            closed[:, 0],
            closed[:, 1],
            color="orange",
            alpha=0.35,
            label="CoM area at the largest push",
        )
    # with a pushing foot, only the configuration it balances on (Fig. 7e)
    phase = np.array(
        [areas.get("balancing", r["balancing"]) == r["balancing"] for r in rows]
    )
    where = (
        " (" + areas["balancing"].replace("+", " + ") + ")"
        if "balancing" in areas
        else ""
    )
    ax.plot(col("com_x")[phase], col("com_y")[phase], label="CoM" + where)
    ax.plot(col("zmp_x")[phase], col("zmp_y")[phase], ".", ms=2, label="ZMP")
    ax.set_aspect("equal")
    ax.set_title("(e) CoM and ZMP over the support polygon")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)


def _plot_potentials(ax: Axes, t: np.ndarray, col: Column, rows: list[dict]) -> None:
    """(f) H of every candidate configuration (log scale), else of the active one."""
    h_keys = sorted({k for r in rows for k in r if k.startswith("H[")})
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m server.app.run_scenario", description=__doc__.split("\n")[0]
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
