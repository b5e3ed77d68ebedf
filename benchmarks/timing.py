"""Small timing helpers shared by the benchmarks: samples, medians, table rows.

Every benchmark row has the columns of :data:`TABLE_HEADER`: what was measured, its
median and 99th percentile (with their units: µs, ms or ×), and a note.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

TABLE_HEADER = "| what | median | p99 | note |\n|---|---:|---:|---|"


def time_calls(fn: Callable[[], object], repeat: int, warmup: int = 20) -> np.ndarray:
    """Wall time of ``repeat`` calls of ``fn`` [µs], after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeat)
    for i in range(repeat):
        start = time.perf_counter()
        fn()
        out[i] = (time.perf_counter() - start) * 1e6
    return out


def summary(samples_us: np.ndarray) -> dict[str, float]:
    return {
        "median_us": float(np.median(samples_us)),
        "p99_us": float(np.percentile(samples_us, 99)),
        "n": float(len(samples_us)),
    }


def row(name: str, samples_us: np.ndarray, note: str = "") -> str:
    """A row of per-call samples [µs]: median and p99 in µs."""
    s = summary(samples_us)
    return text_row(name, f"{s['median_us']:.1f} µs", f"{s['p99_us']:.1f} µs", note)


def ms_row(name: str, samples_ms: np.ndarray | list[float], note: str = "") -> str:
    """A row of per-call samples [ms]: median and p99 in ms."""
    a = np.asarray(samples_ms, dtype=float)
    return text_row(
        name, f"{np.median(a):.1f} ms", f"{np.percentile(a, 99):.1f} ms", note
    )


def text_row(name: str, median: str, p99: str = "", note: str = "") -> str:
    return f"| {name} | {median} | {p99} | {note} |"
