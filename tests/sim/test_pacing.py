"""The pacer keeps simulated time at the target rate in bursts, measures that rate
steadily, sleeps once per burst, and a command ends its sleep.

Oracles: the wall clock (a paced run of known simulated length takes that long),
the number of sleeps a burst length implies, and the state a running,
unwatched simulation hands back to a command.
"""

from __future__ import annotations

import statistics
import threading
import time

import pytest

from server.robot.model_loading import RobotModels
from server.sim.loop import Simulation
from server.sim.pacing import (
    MAX_SLEEP,
    MIN_FACTOR,
    RTF_WINDOW,
    UNWATCHED_BURST,
    WATCHED_BURST,
    Pacer,
)

DT = 0.001  # [s] one tick


class CountingEvent(threading.Event):
    """A real event that counts the waits on it (the pacer's sleeps)."""

    def __init__(self) -> None:
        super().__init__()
        self.waits = 0

    def wait(self, timeout: float | None = None) -> bool:
        self.waits += 1
        return super().wait(timeout)


def run_paced(pacer: Pacer, seconds: float) -> tuple[float, list[float]]:
    """Ticks of DT (no work in them) paced for ``seconds`` of simulated time;
    the wall time it took and the factor measured in each window."""
    sim_time = 0.0
    pacer.reanchor(sim_time)
    windows: list[float] = []
    start = time.monotonic()
    while sim_time < seconds:
        sim_time += DT
        before = pacer.measured
        pacer.pace(sim_time)
        if pacer.measured != before:
            windows.append(pacer.measured)
    return time.monotonic() - start, windows


@pytest.mark.parametrize("burst", [WATCHED_BURST, UNWATCHED_BURST])
def test_paced_in_bursts_at_the_target_rate(burst: float) -> None:
    wake = CountingEvent()
    pacer = Pacer(1.0, wake=wake)
    pacer.set_burst(burst)
    seconds = 2.0
    wall, windows = run_paced(pacer, seconds)
    # simulated time never runs ahead of the wall clock by more than a burst
    assert wall >= seconds - burst - DT
    # one sleep per burst: ≈ seconds / burst (a late wake makes a burst longer)
    assert wake.waits <= seconds / burst * 1.05 + 1
    assert wake.waits >= seconds / burst * 0.5
    # measured at the end of each burst: the windows see the target rate
    assert len(windows) >= int(seconds / RTF_WINDOW) - 2
    assert statistics.median(windows) == pytest.approx(1.0, abs=0.02)


def test_a_command_ends_the_sleep() -> None:
    wake = threading.Event()
    pacer = Pacer(MIN_FACTOR, wake=wake)  # 1 ms simulated: ≥ MAX_SLEEP of wall time
    assert DT / MIN_FACTOR > MAX_SLEEP
    pacer.set_burst(0.0)
    pacer.reanchor(0.0)
    wake.set()  # a command is waiting: no sleep ends by its timeout
    start = time.monotonic()
    for k in range(1, 101):
        pacer.pace(k * DT)
    woken = time.monotonic() - start
    wake.clear()
    start = time.monotonic()
    for k in range(101, 104):
        pacer.pace(k * DT)
    asleep = time.monotonic() - start
    # 100 paces that would each sleep MAX_SLEEP return at once; 3 unwoken ones sleep
    assert asleep >= 3 * MAX_SLEEP * 0.9
    assert woken < 100 * MAX_SLEEP / 5


def test_bad_burst_is_refused_and_changes_nothing() -> None:
    pacer = Pacer(1.0)
    for bad in (-0.001, float("nan"), float("inf"), MAX_SLEEP * 2):
        with pytest.raises(ValueError, match="burst"):
            pacer.set_burst(bad)
        assert pacer.burst == WATCHED_BURST


def test_an_unwatched_simulation_paces_in_long_bursts_and_answers_commands(
    models: RobotModels,
) -> None:
    sim = Simulation(models, realtime_factor=1.0)
    assert sim.pacer.burst == WATCHED_BURST
    sim.set_watched(False)
    assert sim.pacer.burst == UNWATCHED_BURST
    sim.start()
    try:
        time.sleep(0.5)
        times = [sim.submit(lambda s: s.data.time) for _ in range(20)]
        # the loop runs on between commands, and each one reads a later state
        assert all(b >= a for a, b in zip(times, times[1:], strict=False))
        assert times[-1] > 0.3
        sim.set_watched(True)
        assert sim.pacer.burst == WATCHED_BURST
    finally:
        sim.stop()


@pytest.mark.parametrize("again", ["set_target", "reanchor"])
def test_re_anchoring_does_not_forgive_the_lead(again: str) -> None:
    """A new factor (or a pause/resume) re-anchors the pacing clock; if that
    forgave the burst the loop had run ahead, a script setting the factor 300
    times a second ran the lab at 3 × real time."""
    pacer = Pacer(1.0)
    pacer.set_burst(UNWATCHED_BURST)
    seconds, sim_time = 1.0, 0.0
    pacer.reanchor(sim_time)
    start = time.monotonic()
    while sim_time < seconds:
        sim_time += DT
        pacer.pace(sim_time)
        if again == "set_target":
            pacer.set_target(1.0, sim_time)
        else:
            pacer.reanchor(sim_time)
    assert time.monotonic() - start >= seconds - UNWATCHED_BURST - DT


def test_a_flood_of_factor_commands_keeps_real_time(models: RobotModels) -> None:
    sim = Simulation(models, realtime_factor=1.0)
    sim.set_watched(False)
    sim.start()
    try:
        time.sleep(0.3)
        t0, w0 = sim.submit(lambda s: s.data.time), time.monotonic()
        while time.monotonic() - w0 < 2.0:
            sim.submit(lambda s: s.set_realtime_factor(1.0))
        rate = (sim.submit(lambda s: s.data.time) - t0) / (time.monotonic() - w0)
        assert rate < 1.1, rate
    finally:
        sim.stop()
