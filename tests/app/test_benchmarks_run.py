"""The benchmarks run against the current code (a refactor that breaks one fails
here, not at the next ``make bench``)."""

from __future__ import annotations

import re

from benchmarks.bench_controller import table_rows


def test_the_controller_benchmark_measures_both_stances() -> None:
    rows = table_rows(200)
    ticks = [r for r in rows if r.startswith("| controller tick")]
    assert len(ticks) == 2, rows
    for row in ticks:
        median = float(re.search(r"\| ([0-9.]+) µs \|", row).group(1))
        assert 0.0 < median < 1e5, row
    assert any("real-time factor headless" in r for r in rows)
