"""How many labs one machine runs at real time (one ``python -m server`` each).

For each N of ``--counts`` it starts N independent ``python -m server`` processes
(the unit a container runs: viser + API and its simulation process, target
real-time factor 1, the ``standing`` scenario, ``--idle-suspend 0``), lets them
settle, then samples each one's ``realtime_factor`` through ``GET /api/state``
every 0.5 s and the CPU time of its processes from /proc: the server, its
simulation process and the rest (analysis workers), separately. A lab "keeps
real time" when its median factor is ≥ 0.98 (the lab's own 0.5 s window jitters
by about ±2 %).

``--viewers 1`` connects one websocket viewer to each lab (all of them in one
client process, whose CPU is reported on its own: a student's browser runs on the
student's machine). ``--baseline DIR`` runs every row also with the checkout in
DIR (e.g. ``git worktree add /tmp/old <commit>``), alternating, so the two
layouts are compared in the same run on the same machine.

The host column says how fast the machine itself was: the CPU time of a fixed
pure-Python loop just before the row (a VM's speed moves from one hour to the next)
and the CPU time the hypervisor took while the labs ran (``steal`` in /proc/stat).

The CPU one lab needs per simulated second (its CPU seconds per wall second
divided by its real-time factor) is reported per process; ``cores / total``
estimates the capacity of a quiet machine.

Run: ``python -m benchmarks bench_capacity`` (``--counts 1,4,8 --seconds 20
--viewers 0 --baseline DIR``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from benchmarks.lab_process import (
    ROOT,
    LabProcess,
    cpu_by_role,
    cpu_seconds,
    process_tree,
)
from benchmarks.viewer_clients import ViewerProcess

SETTLE = 15.0
"""Seconds after all N servers are up (and their viewers connected) before
sampling [s] (``--settle``): a lab's analysis worker imports for a few seconds
after its server answers."""
SAMPLE_PERIOD = 0.5
"""[s]"""
REAL_TIME = 0.98
"""Median real-time factor that counts as keeping real time."""
ROLES = ("server", "simulation", "other")


def measure_capacity(
    n: int,
    seconds: float = 20.0,
    root: Path = ROOT,
    viewers: int = 0,
    settle: float = SETTLE,
    pin: bool = False,
) -> dict[str, Any]:
    """N labs side by side: per-lab median real-time factor and CPU by process.
    ``pin``: each lab's simulation process on one CPU, in turn (``taskset``)."""
    labs = [LabProcess("--idle-suspend", "0", root=root) for _ in range(n)]
    viewer: ViewerProcess | None = None
    try:
        for lab in labs:
            lab.start()
        if pin:
            pin_simulations(labs)
        if viewers:
            ports = [lab.viser_port for lab in labs]
            viewer = ViewerProcess(ports, viewers, seconds + settle + 10, 2.0)
            viewer.start()
        time.sleep(settle)
        http = [httpx.Client(base_url=lab.api_url, timeout=10.0) for lab in labs]
        samples: list[list[float]] = [[] for _ in labs]
        cpu0 = [lab.cpu_by_pid() for lab in labs]
        viewer_cpu0 = _viewer_cpu(viewer)
        wall0 = time.monotonic()
        load0 = os.getloadavg()[0]
        steal0 = steal_seconds()
        while time.monotonic() - wall0 < seconds:
            time.sleep(SAMPLE_PERIOD)
            for i, client in enumerate(http):
                samples[i].append(client.get("/api/state").json()["realtime_factor"])
        wall = time.monotonic() - wall0
        steal = (steal_seconds() - steal0) / wall
        cpu1 = [lab.cpu_by_pid() for lab in labs]
        viewer_cpu = (_viewer_cpu(viewer) - viewer_cpu0) / wall
        for client in http:
            client.close()
    finally:
        for lab in labs:
            lab.stop()
        if viewer is not None:
            try:
                viewer.results(timeout=30.0)
            except Exception:  # the labs are gone: the viewers' end is moot
                pass
    medians = [float(np.median(s[1:])) for s in samples]
    cpu_taken = [cpu_by_role(c0, c1) for c0, c1 in zip(cpu0, cpu1, strict=True)]
    # CPU per simulated second, by process: what one real-time lab needs alone
    per_sim_second = {
        role: float(
            np.mean(
                [
                    taken[role] / wall / m
                    for taken, m in zip(cpu_taken, medians, strict=True)
                    if m > 0.05
                ]
                or [np.nan]
            )
        )
        for role in ROLES
    }
    return {
        "n": n,
        "viewers": viewers,
        "rtf_medians": medians,
        "rtf_worst": min(medians),
        "real_time": sum(m >= REAL_TIME for m in medians),
        "cpu_per_sim_second": per_sim_second,
        "cpu_total_per_sim_second": float(sum(per_sim_second.values())),
        "viewer_clients_cpu": viewer_cpu,
        "load_average": load0,
        "steal_cores": steal,
    }


def steal_seconds() -> float:
    """CPU time [s] the hypervisor gave to others while this VM wanted it, all
    CPUs (/proc/stat's ``steal``; 0 where there is none)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def host_speed() -> float:
    """CPU time [ms] of a fixed pure-Python loop (best of 5) just before a row:
    the host's own speed, which varies from one hour to the next on a VM."""
    best = float("inf")
    for _ in range(5):
        start = time.thread_time()
        total = 0
        for i in range(200_000):
            total += i * i % 7
        best = min(best, time.thread_time() - start)
    return best * 1e3


def pin_simulations(labs: list[LabProcess]) -> None:
    """Each lab's simulation process (and its threads) on CPU k mod cores."""
    cores = sorted(os.sched_getaffinity(0))
    for k, lab in enumerate(labs):
        for pid in process_tree(lab.pid):
            try:
                comm = Path(f"/proc/{pid}/comm").read_text().strip()
                if comm != "lab-simulation":
                    continue
                for task in Path(f"/proc/{pid}/task").iterdir():
                    os.sched_setaffinity(int(task.name), {cores[k % len(cores)]})
            except OSError:  # it ended meanwhile
                pass


def _viewer_cpu(viewer: ViewerProcess | None) -> float:
    """CPU time [s] of the viewers' client process (0 without one)."""
    if viewer is None or viewer.pid is None:
        return 0.0
    try:
        return cpu_seconds(viewer.pid)
    except OSError:  # it ended
        return 0.0


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_capacity", description=__doc__)
    parser.add_argument("--counts", default="1,2,3,4", help="N, comma-separated")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--viewers", type=int, default=0, help="viewers per lab")
    parser.add_argument("--settle", type=float, default=SETTLE)
    parser.add_argument(
        "--pin",
        choices=("off", "on", "both"),
        default="off",
        help="each lab's simulation process on one CPU, in turn (taskset); "
        "both: every row unpinned, then pinned",
    )
    parser.add_argument(
        "--baseline", type=Path, default=None, help="another checkout to compare"
    )
    args = parser.parse_args()
    counts = [int(c) for c in args.counts.split(",") if c.strip()]
    layouts = [("this checkout", ROOT)]
    if args.baseline is not None:
        layouts.insert(0, (f"baseline {args.baseline}", args.baseline.resolve()))
    pins = {"off": (False,), "on": (True,), "both": (False, True)}[args.pin]
    rows = [
        (name + (", pinned" if pin else ""), root, pin)
        for name, root in layouts
        for pin in pins
    ]
    cores = os.cpu_count() or 1
    print(
        f"{cores} CPUs, load average {os.getloadavg()[0]:.2f} before; each lab at "
        f"target real-time factor 1, {args.viewers} viewer(s) each; "
        f"{args.seconds:.0f} s windows.\n"
    )
    print(
        "| layout | labs N | median RTF per lab (min–max) | at real time | "
        "CPU per simulated s: server / simulation / other [core·s/s] | total | "
        "viewer clients [cores] | load avg | host: calibration loop [ms], "
        "steal [cores] | quiet-machine estimate [labs] |\n"
        "|---|---:|---|---:|---|---:|---:|---:|---|---:|"
    )
    for n in counts:
        for name, root, pin in rows:
            calibration = host_speed()
            r = measure_capacity(n, args.seconds, root, args.viewers, args.settle, pin)
            m = r["rtf_medians"]
            per = r["cpu_per_sim_second"]
            total = r["cpu_total_per_sim_second"]
            print(
                f"| {name} | {n} | {np.median(m):.3f} ({min(m):.2f}–{max(m):.2f}) | "
                f"{r['real_time']}/{n} | "
                + " / ".join(f"{per[k]:.3f}" for k in ROLES)
                + f" | {total:.3f} | {r['viewer_clients_cpu']:.2f} | "
                f"{r['load_average']:.1f} | {calibration:.1f}, "
                f"{r['steal_cores']:.2f} | {cores / total:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
