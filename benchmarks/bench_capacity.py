"""How many simulations one machine runs at real time (one per container).

For N = 1, 2, 3, … it starts N independent ``python -m server`` processes (the
unit a container runs: viser + API and its simulation process, target real-time
factor 1, the ``standing`` scenario, no viewer connected), lets them settle, then
samples each one's ``realtime_factor`` through ``GET /api/state`` every 0.5 s and
the CPU time of its process tree from /proc. A simulation "keeps real time" when
its median factor is ≥ 0.98 (the lab's own 0.5 s window jitters by about ±2 %).

The CPU one simulation needs per simulated second (its CPU seconds per wall
second divided by its real-time factor) predicts the capacity of a quiet machine
— cores / that — even when the machine measured on is shared, which this table
also reports (load average: what else ran).

Run: ``python -m benchmarks bench_capacity`` (``--max-n 4 --seconds 20``).
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import httpx
import numpy as np

from benchmarks.lab_process import LabProcess

SETTLE = 5.0
"""Seconds after all N servers are up before sampling [s]."""
SAMPLE_PERIOD = 0.5
"""[s]"""
REAL_TIME = 0.98
"""Median real-time factor that counts as keeping real time."""


def measure_capacity(n: int, seconds: float = 20.0) -> dict[str, Any]:
    """N servers side by side: per-server median real-time factor and CPU share."""
    labs = [LabProcess() for _ in range(n)]
    try:
        for lab in labs:
            lab.start()
        time.sleep(SETTLE)
        clients = [httpx.Client(base_url=lab.api_url, timeout=10.0) for lab in labs]
        samples: list[list[float]] = [[] for _ in labs]
        cpu0 = [lab.cpu() for lab in labs]
        wall0 = time.monotonic()
        load0 = os.getloadavg()[0]
        while time.monotonic() - wall0 < seconds:
            time.sleep(SAMPLE_PERIOD)
            for i, client in enumerate(clients):
                samples[i].append(client.get("/api/state").json()["realtime_factor"])
        wall = time.monotonic() - wall0
        cpu = [(lab.cpu() - c0) / wall for lab, c0 in zip(labs, cpu0, strict=True)]
        for client in clients:
            client.close()
    finally:
        for lab in labs:
            lab.stop()
    medians = [float(np.median(s[1:])) for s in samples]
    # CPU per simulated second: what one real-time simulation needs on its own
    per_sim_second = [c / m for c, m in zip(cpu, medians, strict=True) if m > 0.05]
    return {
        "n": n,
        "rtf_medians": medians,
        "rtf_worst": min(medians),
        "real_time": sum(m >= REAL_TIME for m in medians),
        "cpu_share_each": float(np.mean(cpu)),
        "cpu_per_sim_second": float(np.mean(per_sim_second or [np.nan])),
        "load_average": load0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_capacity", description=__doc__)
    parser.add_argument("--max-n", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(
        f"{cores} CPUs, load average {os.getloadavg()[0]:.2f} before; each server at "
        f"target real-time factor 1, no viewer; {args.seconds:.0f} s windows.\n"
    )
    print(
        "| servers N | median RTF per server | worst | at real time | "
        "CPU per server [cores] | CPU per simulated s [core·s/s] | load avg | "
        "quiet-machine estimate [servers] |\n"
        "|---:|---|---:|---:|---:|---:|---:|---:|"
    )
    for n in range(1, args.max_n + 1):
        r = measure_capacity(n, args.seconds)
        per = ", ".join(f"{m:.2f}" for m in r["rtf_medians"])
        estimate = cores / r["cpu_per_sim_second"]
        print(
            f"| {n} | {per} | {r['rtf_worst']:.2f} | {r['real_time']}/{n} | "
            f"{r['cpu_share_each']:.2f} | {r['cpu_per_sim_second']:.2f} | "
            f"{r['load_average']:.1f} | {estimate:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
