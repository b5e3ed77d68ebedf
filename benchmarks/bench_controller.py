"""Controller tick and physics step on TALOS, with 2 and 3 balancing contacts.

Rows, measured side by side in one run: the balancing controller's tick with its
breakdown (dynamics / potential, interaction and CoM law / QP / torques and glue),
MuJoCo's step, and the headless real-time factor of simulation + control on one
core (``Simulation.step``: everything the simulation thread does but publishing).

Stances, each in steady state:

* 2 contacts: standing on both feet (scenario ``standing``), hands held by their
  compliances;
* 3 contacts: scenario ``contact_switching`` after its first switch — both feet and
  the right hand on the wall balance, the left hand is a compliance. Measured
  between the end of that switch and the scenario's second switch (17 s).

Each tick is timed in wall time and in this thread's CPU time, and the real-time
factor is given per wall second and per CPU second of the simulating thread: on a
shared machine the difference is time spent waiting for a core.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from benchmarks.timing import TABLE_HEADER, row
from server.robot.model_loading import load_models
from server.scenarios.loading import load_scenario
from server.sim.loop import Simulation

TICKS = 2000
RTF_SECONDS = 3.0
"""Simulated seconds of the headless real-time-factor run [s]."""
SETTLE_SECONDS = 0.5
SECOND_SWITCH = 17.0
"""Time of the contact_switching scenario's second switch [s]."""
KEYS = ("tick_us", "dynamics_us", "potential_us", "qp_us", "torques_us")


def two_contact_stance() -> Simulation:
    sim = Simulation(load_models(), realtime_factor=0.0)
    sim.step(int(SETTLE_SECONDS / sim.dt))
    return sim


def three_contact_stance() -> Simulation:
    """contact_switching after its first switch (feet + right hand on the wall)."""
    spec = load_scenario("contact_switching")
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    ctrl = sim.balance_controller
    while ctrl.switch is not None or len(ctrl.balancing) < 3:
        sim.step(100)
        if sim.data.time > SECOND_SWITCH - 5.0:
            raise RuntimeError(f"no 3-contact stance by t = {sim.data.time:.1f} s")
    sim.step(int(SETTLE_SECONDS / sim.dt))
    return sim


def measure(sim: Simulation, ticks: int) -> dict[str, np.ndarray | float]:
    """Per-tick samples [µs] of the controller (and breakdown) and mj_step."""
    ctrl = sim.balance_controller
    start, cpu_start = time.perf_counter(), time.thread_time()
    sim.step(int(RTF_SECONDS / sim.dt))
    rtf = RTF_SECONDS / (time.perf_counter() - start)
    rtf_cpu = RTF_SECONDS / (time.thread_time() - cpu_start)
    samples = {k: np.empty(ticks) for k in KEYS}
    cpu = np.empty(ticks)
    step = np.empty(ticks)
    m, d, scene = sim.model, sim.data, sim.scene
    for i in range(ticks):
        scene.read_state()
        c0 = time.thread_time_ns()
        scene.tau[:] = ctrl.compute(scene.q, scene.v)
        cpu[i] = (time.thread_time_ns() - c0) / 1e3
        scene.write_torques()
        diagnostics = ctrl.diagnostics()
        for k in KEYS:
            samples[k][i] = getattr(diagnostics, k)
        start = time.perf_counter()
        mujoco.mj_step(m, d)
        step[i] = (time.perf_counter() - start) * 1e6
    return {**samples, "cpu_us": cpu, "step_us": step, "rtf": rtf, "rtf_cpu": rtf_cpu}


def table_rows(ticks: int = TICKS) -> list[str]:
    """The rows of this benchmark (markdown, :data:`TABLE_HEADER` columns)."""
    rows = []
    stances = (
        ("2 contacts (feet)", two_contact_stance),
        ("3 contacts (feet + hand on wall)", three_contact_stance),
    )
    for label, make in stances:
        sim = make()
        ctrl = sim.balance_controller
        assert ctrl.switch is None
        r = measure(sim, ticks)
        assert len(ctrl.balancing) == (2 if label.startswith("2") else 3)
        cpu = float(np.median(r["cpu_us"]))
        rows += [
            row(
                f"controller tick, {label}",
                r["tick_us"],
                f"target: median ≤ 150, p99 ≤ 1000; CPU time median {cpu:.0f}",
            ),
            row("  dynamics (Pinocchio)", r["dynamics_us"]),
            row("  interaction, potential H, ∇H, CoM law", r["potential_us"]),
            row("  wrench QP (piqp)", r["qp_us"]),
            row("  torques eq. (7) + posture (glue)", r["torques_us"]),
            row(f"physics step mj_step, {label}", r["step_us"]),
            f"| real-time factor headless, {label} | {r['rtf']:.2f} × | | "
            f"target ≥ 3, one core; {RTF_SECONDS:.0f} s simulated; per CPU second of "
            f"this thread: {r['rtf_cpu']:.2f} × |",
        ]
        # the same stance with the actuation-aware sets (issue 13), in this run
        sim.configure_controller(None, {}, True)
        r = measure(sim, ticks)
        rows += [
            row(
                f"  tick with actuation-aware sets, {label}",
                r["tick_us"],
                f"rows of every limb in the QP; {ctrl.actuation_rebuilds} set "
                "rebuilds in the run",
            ),
            row("    wrench QP (piqp), actuation-aware", r["qp_us"]),
        ]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_controller", description=__doc__)
    parser.add_argument("--ticks", type=int, default=TICKS, help="ticks per stance")
    args = parser.parse_args()
    print(TABLE_HEADER)
    for line in table_rows(args.ticks):
        print(line, flush=True)


if __name__ == "__main__":
    main()
