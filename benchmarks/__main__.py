"""``make bench``: one table, every row measured side by side in the same run.

Rows: the controller tick (median, p99; dynamics / potential / QP / glue) with 2 and
3 balancing contacts, MuJoCo's step, the headless real-time factor
(benchmarks/bench_controller.py); the real-time factor of the running lab with 1, 5
and 10 websocket viewers (benchmarks/bench_viewers.py); the GIWC per contact
configuration by the controller's route, the project's exact route and the naive
exact route (benchmarks/bench_giwc.py); ``POST /api/analysis/equilibrium`` latency;
the API round-trip latency under load (benchmarks/bench_load.py); suspended idle
labs: their CPU, memory and wake time (benchmarks/bench_idle.py). The machine (CPU
model, cores, load average before and after) is printed with the table.

    python -m benchmarks [--quick | --long] [--only controller viewers ...]
    python -m benchmarks bench_giwc [options]   # one benchmark's own, fuller tables

The default run takes a few minutes; ``--long`` measures longer windows and adds
the 4-contact GIWC (the exact routes take minutes there).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import platform
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from benchmarks.timing import TABLE_HEADER, ms_row, text_row

SECTIONS = ("controller", "viewers", "giwc", "equilibrium", "load", "idle")
VIEWER_COUNTS = (1, 5, 10)
EQUILIBRIUM_REQUESTS = 60
"""Sequential ``POST /api/analysis/equilibrium`` requests timed."""


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def load_average() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def controller_rows(args: argparse.Namespace) -> list[str]:
    from benchmarks.bench_controller import table_rows

    return table_rows(1000 if args.quick else 5000 if args.long else 2000)


def viewer_rows(args: argparse.Namespace) -> list[str]:
    import benchmarks.bench_viewers as bv

    bv.WARMUP, bv.WINDOW = (
        (3.0, 4.0) if args.quick else (4.0, 30.0 if args.long else 8.0)
    )
    rows = []
    for count in VIEWER_COUNTS:
        with contextlib.redirect_stdout(io.StringIO()):  # viser's start-up banner
            r = bv._measure(count)
        note = (
            f"paced to 1×: p10 {r['rtf_p10']:.3f}, stream thread CPU "
            f"{100 * r['stream_cpu']:.0f} %, {r['frames_hz']:.0f} frames/s"
        )
        if r["connected"] < count:
            note += f"; only {r['connected']} connected"
        if r["fallen"]:
            note += "; robot fell"
        rows.append(
            text_row(
                f"real-time factor, lab with {count} viewer(s)",
                f"{r['rtf_median']:.3f} ×",
                "",
                note,
            )
        )
    return rows


def giwc_rows(args: argparse.Namespace) -> list[str]:
    from benchmarks.bench_giwc import STANCES, giwc_rows

    stances = [s for s in STANCES if args.long or s != "4 contacts"]
    return giwc_rows(stances, naive_timeout=60.0 if args.long else 10.0)


def equilibrium_rows(args: argparse.Namespace) -> list[str]:
    from benchmarks.bench_load import STANCE
    from benchmarks.lab_process import LabProcess

    n = 20 if args.quick else EQUILIBRIUM_REQUESTS
    latencies = []
    with LabProcess() as lab, httpx.Client(base_url=lab.api_url, timeout=30.0) as api:
        for i in range(n + 5):
            start = time.perf_counter()
            response = api.post("/api/analysis/equilibrium", json=STANCE)
            elapsed = (time.perf_counter() - start) * 1e3
            response.raise_for_status()
            if i >= 5:  # warm-up
                latencies.append(elapsed)
    return [
        ms_row(
            "POST /api/analysis/equilibrium (2 feet), round trip",
            latencies,
            f"{n} sequential requests to a running lab (simulation at 1×)",
        )
    ]


def load_rows(args: argparse.Namespace) -> list[str]:
    """The load case with the simulation in its own process (the default) and,
    alternately, in the server's process (``--in-process``): side by side."""
    from benchmarks.bench_load import measure_load

    viewers, rate = 20, 50.0
    seconds = 10.0 if args.quick else 60.0 if args.long else 20.0
    rows = []
    for label, server_args in (
        ("simulation process", ()),
        ("one process, --in-process", ("--in-process",)),
    ):
        r = measure_load(
            viewers=viewers, rate=rate, seconds=seconds, server_args=server_args
        )
        note = (
            f"{viewers} viewers + {r['rate_achieved']:.0f} req/s for {seconds:.0f} s: "
            f"RTF median {r['rtf_median']:.3f} (p10 {r['rtf_p10']:.3f}, min "
            f"{r['rtf_min']:.3f}), server {r['server_cpu_cores']:.2f} cores, RSS "
            f"{r['rss_growth_pct']:+.1f} %, {r['viewers_dropped']} viewers dropped, "
            f"{r['http_5xx_or_failed']} failed requests"
        )
        rows.append(
            text_row(
                f"API round trip under load, {label}",
                f"{r['latency_median_ms']:.1f} ms",
                f"{r['latency_p99_ms']:.1f} ms",
                note,
            )
        )
    return rows


def idle_rows(args: argparse.Namespace) -> list[str]:
    """Suspended labs (benchmarks/bench_idle.py): CPU, RSS, wake latency."""
    from benchmarks.bench_idle import measure_idle, summary

    r = measure_idle(3, 10.0 if args.quick else 60.0 if args.long else 20.0)
    names = ("idle lab: CPU", "idle lab: awake for comparison", "idle lab: RSS")
    names += ("idle lab: wake",)
    return [
        text_row(name, "", "", line)
        for name, line in zip(names, summary(r), strict=True)
    ]


ROWS = {
    "controller": controller_rows,
    "viewers": viewer_rows,
    "giwc": giwc_rows,
    "equilibrium": equilibrium_rows,
    "load": load_rows,
    "idle": idle_rows,
}


def run_table(args: argparse.Namespace) -> int:
    print(
        f"# make bench — {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\n\n"
        f"Machine: {cpu_model()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}; load average {load_average()} (1, 5, 15 min) "
        "before the run.\n"
    )
    start = time.monotonic()
    lines = [TABLE_HEADER]
    for section in args.only or SECTIONS:
        t0 = time.monotonic()
        try:
            lines += ROWS[section](args)
        except Exception as exc:  # one failing section must not hide the others
            lines.append(text_row(f"{section}: failed", "", "", repr(exc)[:200]))
        print(f"(measured {section} in {time.monotonic() - t0:.0f} s)", flush=True)
    print()
    print("\n".join(lines))
    print(
        f"\nLoad average {load_average()} after the run; "
        f"{time.monotonic() - start:.0f} s in total."
    )
    return 0


def run_module(argv: list[str]) -> int:
    """The older form: ``python -m benchmarks bench_giwc [options] [bench_x ...]``;
    the options after a benchmark's name are its own."""
    groups: list[list[str]] = []
    for arg in argv:
        if arg.startswith("bench_"):
            groups.append([arg])
        else:
            groups[-1].append(arg)
    for name, *options in groups:
        module = importlib.import_module(f"benchmarks.{name}")
        print(f"## {name}\n")
        saved, sys.argv = sys.argv, [name, *options]  # it parses its own options
        try:
            module.main()
        finally:
            sys.argv = saved
        print()
    return 0


def main(argv: list[str]) -> int:
    if argv and argv[0].startswith("bench_"):
        return run_module(argv)
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--quick", action="store_true", help="short windows (~2 min)")
    length.add_argument("--long", action="store_true", help="long windows (~10 min)")
    parser.add_argument(
        "--only", nargs="+", choices=SECTIONS, help="measure only these sections"
    )
    args = parser.parse_args(argv)
    np.set_printoptions(precision=3)
    return run_table(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
