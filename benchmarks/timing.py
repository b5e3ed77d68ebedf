"""Small timing helpers shared by the benchmarks: medians and percentiles in µs."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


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
    s = summary(samples_us)
    return f"| {name} | {s['median_us']:.1f} | {s['p99_us']:.1f} | {note} |"


TABLE_HEADER = "| what | median [µs] | p99 [µs] | note |\n|---|---:|---:|---|"
