"""Real-time factor of the running lab with 1, 5 and 10 connected viewers.

The lab (simulation thread + viser streaming thread) runs in this process. The
viewers are real websocket clients in a **separate process**, so their own cost does
not land on the lab's GIL (benchmarks/viewer_clients.py: each receives the scene
backlog and then the live stream, and counts what it gets; it does not render —
rendering is the browser's cost, on the viewer's machine). The robot is kept moving by a
0.5 Hz ±40 N hand force, so poses and overlays stream continuously (a still robot
sends almost nothing).

Run: ``python -m benchmarks bench_viewers`` (or ``make bench ARGS=bench_viewers``).
Prints one markdown table of medians over the measurement window.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import threading
import time
from dataclasses import replace

import numpy as np

from benchmarks.viewer_clients import ViewerProcess

VIEWER_COUNTS = (0, 1, 5, 10)
"""0 is the reference: the lab streaming to nobody."""
WIGGLE = 40.0
"""Amplitude of the 0.5 Hz hand force that keeps the robot moving [N]."""
WARMUP = 4.0
"""Seconds after all viewers connected before measuring [s]."""
WINDOW = 12.0
"""Measurement window [s]."""
SAMPLE_PERIOD = 0.5
"""Real-time-factor sampling period [s] (the lab measures it over 0.5 s)."""


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _measure(count: int) -> dict[str, float]:
    from server.app.lab import BalanceLab, LabConfig
    from server.sim.commands import AddForce

    config = replace(LabConfig(), api_port=_free_port(), viser_port=_free_port())
    lab = BalanceLab(config)
    lab.start()
    stop = threading.Event()

    def wiggle() -> None:  # keep the robot (and so the stream) moving
        t0 = time.monotonic()
        while not stop.wait(0.1):
            fx = WIGGLE * math.sin(2 * math.pi * 0.5 * (time.monotonic() - t0))
            lab.sim.run(
                AddForce(
                    "right_hand", (fx, 0.0, 0.0), source="bench", replaces=("bench",)
                )
            )

    wiggler = threading.Thread(target=wiggle, daemon=True)
    try:
        time.sleep(2.0)  # settle
        wiggler.start()
        total = WARMUP + WINDOW + 2.0
        viewers = ViewerProcess(config.viser_port, count, total, WARMUP)
        if count:
            viewers.start()
        deadline = time.monotonic() + 30.0
        while len(lab.viser.get_clients()) < count and time.monotonic() < deadline:
            time.sleep(0.05)
        connected = len(lab.viser.get_clients())
        time.sleep(WARMUP)
        view = lab.view
        rtf, fallen = [], False
        busy0, frames0, wall0 = view.busy_seconds, view.frames_sent, time.monotonic()
        cpu0 = time.process_time()
        while time.monotonic() - wall0 < WINDOW:
            time.sleep(SAMPLE_PERIOD)
            snap = lab.sim.snapshot
            rtf.append(snap.realtime_factor)
            fallen |= snap.status == "fallen"
        wall = time.monotonic() - wall0
        stream_cpu = (view.busy_seconds - busy0) / wall
        process_cpu = (time.process_time() - cpu0) / wall
        frames = (view.frames_sent - frames0) / wall
        stats = viewers.results(timeout=30.0) if count else []
    finally:
        stop.set()
        lab.stop()
    received = np.array([s.received_bytes for s in stats] or [0], dtype=float)
    return {
        "viewers": count,
        "connected": connected,
        "rtf_median": float(np.median(rtf)),
        "rtf_p10": float(np.percentile(rtf, 10)),
        "stream_cpu": stream_cpu,
        "process_cpu": process_cpu,
        "frames_hz": frames,
        "kib_per_viewer_s": float(np.median(received)) / (total - WARMUP) / 1024.0,
        "fallen": fallen,
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_viewers", description=__doc__)
    parser.add_argument(
        "--viewers",
        type=int,
        nargs="+",
        default=list(VIEWER_COUNTS),
        help="viewer counts to measure (default: 0 1 5 10)",
    )
    args = parser.parse_args()
    load = os.getloadavg()
    print(
        f"{os.cpu_count()} CPUs, load average {load[0]:.2f} before the run; target "
        f"real-time factor 1.0; {WINDOW:.0f} s windows sampled every "
        f"{SAMPLE_PERIOD} s.\n"
    )
    print(
        "| viewers | median real-time factor | p10 | stream thread CPU | "
        "lab process CPU | frames/s | live stream per viewer [KiB/s] | note |\n"
        "|---:|---:|---:|---:|---:|---:|---:|---|"
    )
    for count in args.viewers:
        r = _measure(count)
        note = [] if r["connected"] >= count else [f"only {r['connected']} connected"]
        if r["fallen"]:
            note.append("robot fell")
        print(
            f"| {count} | {r['rtf_median']:.3f} | {r['rtf_p10']:.3f} | "
            f"{100 * r['stream_cpu']:.0f} % | {100 * r['process_cpu']:.0f} % | "
            f"{r['frames_hz']:.1f} | {r['kib_per_viewer_s']:.0f} | "
            f"{', '.join(note)} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
