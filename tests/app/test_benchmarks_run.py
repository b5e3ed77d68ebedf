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


def test_the_capacity_benchmark_splits_the_cpu_by_process() -> None:
    """One lab, a short window: its RTF, and CPU for the server and the
    simulation process apart (the simulation is the larger one at real time)."""
    from benchmarks.bench_capacity import measure_capacity

    r = measure_capacity(1, seconds=3.0, settle=2.0)
    assert r["n"] == 1 and len(r["rtf_medians"]) == 1
    assert 0.3 < r["rtf_medians"][0] < 1.2, r
    per = r["cpu_per_sim_second"]
    assert per["simulation"] > per["server"] > 0.0, per
    assert r["cpu_total_per_sim_second"] >= per["simulation"]
    assert min(per.values()) >= 0.0, per


def test_cpu_by_role_counts_each_process_from_its_own_start() -> None:
    """A worker that ended in the window takes nothing away from its role (it
    had made 'other' negative in a 12-lab row); one that started counts in full."""
    from benchmarks.lab_process import cpu_by_role

    before = {1: ("server", 10.0), 2: ("simulation", 50.0), 3: ("other", 7.0)}
    after = {1: ("server", 10.5), 2: ("simulation", 52.0), 4: ("other", 0.25)}
    assert cpu_by_role(before, after) == {
        "server": 0.5,
        "simulation": 2.0,
        "other": 0.25,
    }


def test_the_server_speed_benchmark_reads_an_unpaced_server() -> None:
    from benchmarks.bench_server_speed import server_rtf

    rtf, cpu = server_rtf(seconds=3.0)
    assert rtf > 1.0, rtf  # unpaced: faster than real time on any machine we run
    assert cpu > 0.3, cpu  # the unpaced simulation keeps (up to) a core busy


def test_the_loop_pair_benchmark_runs_two_checkouts_at_once() -> None:
    from benchmarks.bench_loop_pair import pair
    from benchmarks.lab_process import ROOT

    ours, theirs = pair(ROOT, 300, swap=True)  # this checkout against itself
    assert 0.0 < ours < 1e5 and 0.0 < theirs < 1e5, (ours, theirs)
