"""The server path keeps the headless speed: the unpaced real-time factor of
``python -m server`` beside the headless loop's, measured alternately in one run.

* headless: ``Simulation.step`` in this process (what bench_controller's "real-time
  factor headless" row measures: everything the simulation thread does but
  publishing), ``standing``, after 0.5 s of settling, over ``--sim-seconds``;
* server: ``python -m server --realtime-factor 0`` (its simulation process, the
  view, the API; ``standing``; no viewer unless ``--viewers``), its own
  ``realtime_factor`` read through ``GET /api/state`` every 0.5 s over
  ``--seconds`` after a settling time, median.

Rounds alternate (headless, server, headless, server, …) so a machine that
changes speed during the run changes both. The ratio server / headless is the
issue's figure (target ≥ 0.85). ``--baseline DIR`` adds, in each round, the server
of another checkout (a ``git worktree`` of an older commit).

Run: ``python -m benchmarks bench_server_speed`` (``--rounds 3 --seconds 10
--baseline DIR``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import httpx
import numpy as np

from benchmarks.bench_controller import two_contact_stance
from benchmarks.lab_process import ROOT, LabProcess
from benchmarks.viewer_clients import ViewerProcess

SETTLE = 4.0
"""Seconds after the server is up before sampling [s]."""
SAMPLE_PERIOD = 0.5


def headless_rtf(sim_seconds: float) -> float:
    sim = two_contact_stance()
    start = time.perf_counter()
    sim.step(int(round(sim_seconds / sim.dt)))
    return sim_seconds / (time.perf_counter() - start)


def server_rtf(
    seconds: float, viewers: int = 0, root: Path = ROOT
) -> tuple[float, float]:
    """(median unpaced real-time factor, CPU of the server's processes [cores])."""
    with LabProcess("--realtime-factor", "0", "--idle-suspend", "0", root=root) as lab:
        clients = None
        if viewers:
            clients = ViewerProcess(lab.viser_port, viewers, seconds + SETTLE + 5, 2.0)
            clients.start()
        time.sleep(SETTLE)
        samples = []
        cpu0, wall0 = lab.cpu(), time.monotonic()
        with httpx.Client(base_url=lab.api_url, timeout=10.0) as http:
            while time.monotonic() - wall0 < seconds:
                time.sleep(SAMPLE_PERIOD)
                samples.append(http.get("/api/state").json()["realtime_factor"])
        cpu = (lab.cpu() - cpu0) / (time.monotonic() - wall0)
        if clients is not None:
            try:
                clients.results(timeout=30.0)
            except Exception:
                pass
    return float(np.median(samples[1:])), cpu


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_server_speed", description=__doc__)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--sim-seconds", type=float, default=5.0)
    parser.add_argument("--viewers", type=int, default=0)
    parser.add_argument("--baseline", type=Path, default=None)
    args = parser.parse_args()
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before; "
        f"standing, unpaced, {args.viewers} viewer(s) on the server.\n"
    )
    base = args.baseline.resolve() if args.baseline is not None else None
    print(
        "| round | headless RTF | server RTF | server / headless | "
        "server CPU [cores] |"
        + (" baseline server RTF | baseline / headless |" if base else "")
        + "\n|---:|---:|---:|---:|---:|"
        + ("---:|---:|" if base else "")
    )
    heads, servers, ratios, base_ratios = [], [], [], []
    for k in range(args.rounds):
        head = headless_rtf(args.sim_seconds)
        old = None
        if base is not None and k % 2:  # the two servers in turn go first
            old, _ = server_rtf(args.seconds, args.viewers, base)
        serv, cpu = server_rtf(args.seconds, args.viewers)
        if base is not None and old is None:
            old, _ = server_rtf(args.seconds, args.viewers, base)
        heads.append(head)
        servers.append(serv)
        ratios.append(serv / head)
        extra = ""
        if old is not None:
            base_ratios.append(old / head)
            extra = f" {old:.2f} × | {old / head:.2f} |"
        print(
            f"| {k + 1} | {head:.2f} × | {serv:.2f} × | {serv / head:.2f} | "
            f"{cpu:.2f} |" + extra,
            flush=True,
        )
    print(
        f"| median | {np.median(heads):.2f} × | {np.median(servers):.2f} × | "
        f"{np.median(ratios):.2f} | |"
        + (f" | {np.median(base_ratios):.2f} |" if base else "")
    )


if __name__ == "__main__":
    main()
