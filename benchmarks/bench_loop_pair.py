"""The headless loop of two checkouts at the same time, one per CPU: what one
simulated millisecond costs in each, on the same machine at the same moment.

On a VM whose speed moves by up to 1.5 × within a minute, two loops timed one after
the other compare the host's moods more than the code. Here both run together,
each pinned to its own CPU (``taskset``), unpaced, ``standing`` settled for 0.3 s,
``Simulation.step`` for ``--ticks`` ticks (everything the simulation thread does but
publishing); in the next round they swap CPUs. Each round gives both loops' CPU
time per tick (their process's, ``time.process_time``: the loop is its only busy
thread) and their ratio; the table ends with the medians.

Run: ``python -m benchmarks bench_loop_pair --baseline DIR`` (``--rounds 6
--ticks 6000``; DIR: a ``git worktree`` of another commit).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from benchmarks.lab_process import ROOT

CHILD = """
import sys, time
from server.robot.model_loading import load_models
from server.sim.loop import Simulation
sim = Simulation(load_models(), realtime_factor=0.0)
sim.step(300)
ticks = int(sys.argv[1])
cpu = time.process_time()
sim.step(ticks)
print((time.process_time() - cpu) / ticks * 1e6)
"""


def loop_cost(root: Path, cpu: int, ticks: int) -> subprocess.Popen:
    """Start the loop of the checkout ``root`` on CPU ``cpu``; it prints µs/tick."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.Popen(
        ["taskset", "-c", str(cpu), sys.executable, "-c", CHILD, str(ticks)],
        cwd=root,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )


def pair(baseline: Path, ticks: int, swap: bool) -> tuple[float, float]:
    """(this checkout's, the baseline's) CPU per tick [µs], run together."""
    cpus = (1, 0) if swap else (0, 1)
    ours = loop_cost(ROOT, cpus[0], ticks)
    theirs = loop_cost(baseline, cpus[1], ticks)
    out = []
    for proc in (ours, theirs):
        stdout, _ = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"loop exited with {proc.returncode}")
        out.append(float(stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_loop_pair", description=__doc__)
    parser.add_argument("--baseline", type=Path, required=True)
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--ticks", type=int, default=6000)
    args = parser.parse_args()
    if (os.cpu_count() or 1) < 2:
        raise SystemExit("bench_loop_pair needs 2 CPUs (one loop on each)")
    base = args.baseline.resolve()
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before; "
        f"standing, unpaced, {args.ticks} ticks per loop; baseline {base}.\n"
    )
    print(
        "| round | this checkout [µs CPU per tick] | baseline [µs CPU per tick] | "
        "this / baseline |\n|---:|---:|---:|---:|"
    )
    ours, theirs = [], []
    for k in range(args.rounds):
        a, b = pair(base, args.ticks, swap=bool(k % 2))
        ours.append(a)
        theirs.append(b)
        print(f"| {k + 1} | {a:.0f} | {b:.0f} | {a / b:.2f} |", flush=True)
    ratios = np.array(ours) / np.array(theirs)
    print(
        f"| median | {np.median(ours):.0f} | {np.median(theirs):.0f} | "
        f"{np.median(ratios):.2f} |"
    )


if __name__ == "__main__":
    main()
