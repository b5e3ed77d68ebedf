"""What an idle lab costs: CPU and memory of suspended labs, and how fast they wake.

It starts N ``python -m server`` processes with a short ``--idle-suspend`` (the
``standing`` scenario, no viewer, no request but ``GET /api/health``, which does not
count as use), waits until each says it is suspended, then reads from /proc over a
window: the CPU of the server process and of its simulation process separately (the
analysis workers with the server's other children), and the RSS of each. For
comparison, in the same run, one lab that never suspends (``--idle-suspend 0``)
standing with nobody watching. Then it wakes each suspended lab, once by an API
request (``GET /api/state``) and once by a raw viser websocket client, and reports
how long until simulated time moves again.

How many suspended labs a machine holds is a matter of memory (their CPU is ~0):
the machine's memory divided by the RSS of one lab.

Run: ``python -m benchmarks bench_idle`` (``--labs 3 --seconds 20``).
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import viser
from websockets.sync.client import connect

from benchmarks.lab_process import LabProcess, cpu_seconds, process_tree, rss_bytes
from benchmarks.viewer_clients import hello

IDLE = 3.0
"""The measured labs' ``--idle-suspend`` [s]."""
SETTLE = 3.0
"""Seconds after suspension (or start, for the awake lab) before measuring [s]."""
QUIET = 0.01
"""The window starts once the suspended labs' analysis workers (which import
SciPy and the GIWC code at start, at a lower priority) use less than this [cores]."""
MIB = 1024 * 1024


def roles(lab: LabProcess) -> dict[str, list[int]]:
    """The lab's processes: ``server``, ``simulation``, ``other`` (analysis
    workers, multiprocessing's helpers)."""
    out: dict[str, list[int]] = {"server": [lab.pid], "simulation": [], "other": []}
    for pid in process_tree(lab.pid)[1:]:
        try:
            comm = Path(f"/proc/{pid}/comm").read_text().strip()
        except OSError:
            continue
        out["simulation" if comm == "lab-simulation" else "other"].append(pid)
    return out


def _sum(measure: Any, pids: list[int]) -> float:
    total = 0.0
    for pid in pids:
        try:
            total += measure(pid)
        except (OSError, RuntimeError):
            pass
    return total


def health(lab: LabProcess) -> dict[str, Any]:
    return httpx.get(f"{lab.api_url}/api/health", timeout=10.0).json()


def wait_for(lab: LabProcess, suspended: bool, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while health(lab)["suspended"] != suspended:
        if time.monotonic() > deadline:
            raise RuntimeError(f"lab not suspended={suspended} within {timeout} s")
        time.sleep(0.1)


def measure_window(labs: list[LabProcess], seconds: float) -> list[dict[str, float]]:
    """CPU [cores] and RSS [MiB] per role of each lab over ``seconds``."""
    tables = [roles(lab) for lab in labs]
    cpu0 = [{r: _sum(cpu_seconds, p) for r, p in t.items()} for t in tables]
    wall0 = time.monotonic()
    time.sleep(seconds)
    wall = time.monotonic() - wall0
    out = []
    for table, start in zip(tables, cpu0, strict=True):
        row = {}
        for role, pids in table.items():
            row[f"cpu_{role}"] = (_sum(cpu_seconds, pids) - start[role]) / wall
            row[f"rss_{role}"] = _sum(rss_bytes, pids) / MIB
        out.append(row)
    return out


def _wait_for_quiet_workers(labs: list[LabProcess], timeout: float = 120.0) -> None:
    """Wait until the labs' other processes (analysis workers) have started."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rows = measure_window(labs, 2.0)
        if max(r["cpu_other"] for r in rows) < QUIET:
            return


def wake_latency(lab: LabProcess, how: str) -> float:
    """Seconds from the waking use until simulated time moves again."""
    t0 = health(lab)["time"]
    start = time.monotonic()
    socket = None
    if how == "api":
        httpx.get(f"{lab.api_url}/api/state", timeout=10.0)
    else:
        socket = connect(
            f"ws://127.0.0.1:{lab.viser_port}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
            open_timeout=20,
        )
        socket.send(hello())
    try:
        while health(lab)["time"] <= t0:
            if time.monotonic() - start > 30.0:
                raise RuntimeError("the lab did not wake within 30 s")
            time.sleep(0.01)
        return time.monotonic() - start
    finally:
        if socket is not None:
            socket.close()


def _start_all(labs: list[LabProcess]) -> None:
    errors: list[BaseException] = []

    def start(lab: LabProcess) -> None:
        try:
            lab.start()
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=start, args=(lab,)) for lab in labs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]


def measure_idle(n: int = 3, seconds: float = 20.0) -> dict[str, Any]:
    """N suspended labs and one awake idle lab, side by side; then the wakes."""
    asleep = [LabProcess("--idle-suspend", f"{IDLE:g}") for _ in range(n)]
    awake = LabProcess("--idle-suspend", "0")
    try:
        _start_all([*asleep, awake])
        for lab in asleep:
            wait_for(lab, suspended=True)
        time.sleep(SETTLE)
        _wait_for_quiet_workers(asleep)
        load0 = os.getloadavg()[0]
        rows = measure_window([*asleep, awake], seconds)
        still = all(health(lab)["suspended"] for lab in asleep)
        wakes = {"api": [], "viewer": []}
        for lab in asleep:
            wakes["api"].append(wake_latency(lab, "api"))
            wait_for(lab, suspended=True)
            wakes["viewer"].append(wake_latency(lab, "viewer"))
    finally:
        for lab in [*asleep, awake]:
            lab.stop()

    def mean(key: str, part: list[dict[str, float]]) -> float:
        return float(np.mean([r[key] for r in part]))

    sleeping = rows[:n]
    return {
        "n": n,
        "seconds": seconds,
        "load_average": load0,
        "stayed_suspended": still,
        **{f"asleep_{k}": mean(k, sleeping) for k in rows[0]},
        "asleep_cpu_max_simulation": max(r["cpu_simulation"] for r in sleeping),
        "asleep_cpu_max_server": max(r["cpu_server"] for r in sleeping),
        **{f"awake_{k}": v for k, v in rows[n].items()},
        "wake_api_s": wakes["api"],
        "wake_viewer_s": wakes["viewer"],
        "memory_mib": os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / MIB,
    }


def summary(r: dict[str, Any]) -> list[str]:
    """The figures as lines of text (the table rows of ``make bench``)."""
    rss = r["asleep_rss_server"] + r["asleep_rss_simulation"] + r["asleep_rss_other"]
    fits = int(r["memory_mib"] * 0.8 // rss)
    return [
        f"suspended lab (mean of {r['n']}, {r['seconds']:.0f} s): server "
        f"{100 * r['asleep_cpu_server']:.2f} % of a core (max "
        f"{100 * r['asleep_cpu_max_server']:.2f}), simulation process "
        f"{100 * r['asleep_cpu_simulation']:.2f} % (max "
        f"{100 * r['asleep_cpu_max_simulation']:.2f}), analysis workers "
        f"{100 * r['asleep_cpu_other']:.2f} %; stayed suspended: "
        f"{r['stayed_suspended']}",
        f"awake lab, nobody watching (--idle-suspend 0): server "
        f"{100 * r['awake_cpu_server']:.1f} %, simulation process "
        f"{100 * r['awake_cpu_simulation']:.1f} %",
        f"RSS of a suspended lab: server {r['asleep_rss_server']:.0f} MiB + "
        f"simulation {r['asleep_rss_simulation']:.0f} MiB + analysis workers "
        f"{r['asleep_rss_other']:.0f} MiB = {rss:.0f} MiB; {fits} such labs in 80 % "
        f"of this machine's {r['memory_mib'] / 1024:.0f} GiB",
        "wake to moving simulated time: by GET /api/state "
        + ", ".join(f"{w:.2f}" for w in r["wake_api_s"])
        + " s; by a viewer connecting "
        + ", ".join(f"{w:.2f}" for w in r["wake_viewer_s"])
        + " s",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_idle", description=__doc__)
    parser.add_argument("--labs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before; "
        f"{args.labs} labs with --idle-suspend {IDLE:g}, one with 0.\n"
    )
    r = measure_idle(args.labs, args.seconds)
    print("\n".join(f"- {line}" for line in summary(r)))
    print(f"\nload average {r['load_average']:.2f} during the window")


if __name__ == "__main__":
    main()
