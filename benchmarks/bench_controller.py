"""Controller tick and physics step on TALOS, with 2 and 3 balancing contacts.

Prints one table of medians and 99th percentiles measured side by side in one run:
the balancing controller's tick with its breakdown (dynamics / potential / QP /
torques and glue), MuJoCo's step, and the headless real-time factor of
simulation + control on one core.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from benchmarks.timing import TABLE_HEADER, row
from server.model_loading import load_models
from server.simulation import Simulation

TICKS = 3000


def measure(sim: Simulation, label: str) -> list[str]:
    ctrl = sim.balance_controller
    sim.step(500)  # settle
    keys = ("tick_us", "dynamics_us", "potential_us", "qp_us", "torques_us")
    samples = {k: np.empty(TICKS) for k in keys}
    step = np.empty(TICKS)
    m, d = sim.model, sim.data
    for i in range(TICKS):
        sim.map.q_pin(d.qpos, sim._q)
        sim.map.v_pin(d.qpos, d.qvel, sim._v)
        sim._tau[:] = ctrl.compute(sim._q, sim._v)
        sim.map.ctrl_from_tau(sim._tau, d.ctrl)
        info = ctrl.info()
        for k in keys:
            samples[k][i] = info[k]
        start = time.perf_counter()
        mujoco.mj_step(m, d)
        step[i] = (time.perf_counter() - start) * 1e6
    rows = [
        row(
            f"controller tick, {label}",
            samples["tick_us"],
            "target: median ≤ 150, p99 ≤ 1000",
        ),
        row("  dynamics (Pinocchio)", samples["dynamics_us"]),
        row("  potential H, ∇H + CoM law", samples["potential_us"]),
        row("  wrench QP (piqp)", samples["qp_us"]),
        row("  torques eq. (7) + posture (glue)", samples["torques_us"]),
        row(f"physics step mj_step, {label}", step),
    ]
    sim_seconds = 5.0
    start = time.perf_counter()
    sim.step(int(sim_seconds / sim.dt))
    rtf = sim_seconds / (time.perf_counter() - start)
    rows.append(
        f"| real-time factor headless, {label} | {rtf:.2f} × | | target ≥ 3, one core |"
    )
    return rows


def main() -> None:
    models = load_models()
    print(TABLE_HEADER)
    sim = Simulation(models, realtime_factor=0.0)
    for line in measure(sim, "2 contacts (feet)"):
        print(line)
    sim = Simulation(models, realtime_factor=0.0)
    # a third balancing contact: the right hand, held where it is (benchmark only)
    sim.balance_controller.set_contact_configuration(
        ("left_foot", "right_foot", "right_hand"), ("left_hand",)
    )
    for line in measure(sim, "3 contacts (feet + hand)"):
        print(line)


if __name__ == "__main__":
    main()
