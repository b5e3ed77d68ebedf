"""Pacing of the simulation loop against the wall clock, and the measured
real-time factor.

Simulated time advances ``target`` times as fast as the wall clock (0 = as fast as
possible). The loop runs in bursts: it sleeps only once it is :attr:`Pacer.burst`
ahead of the wall clock (2 ms while a viewer watches, 20 ms while nobody does), and
forgives lateness larger than 0.1 s instead of racing to catch up. A sleep ends
early when the ``wake`` event is set (a command came in), so a longer burst does
not delay commands; the loop then serves the command and sleeps on (a stream of
commands must not run it faster), and a re-anchor keeps the lead it had run ahead.

Why bursts: every sleep hands the CPU to another process (or, on a VM, back to the
hypervisor), and the next tick starts with cold caches. With 8 labs on 2 cores,
20 ms bursts took 8–32 % less of the simulation process's CPU per simulated second
than 2 ms bursts (≈ 400 sleeps a second per lab) in the same run; one lab alone
gains nothing (README, "How many labs per machine", *Pacing in bursts*). The 3-D view
needs the short bursts: it samples the latest snapshot at 30 Hz, and simulated
time arriving in 20 ms jumps would make the motion judder.
"""

from __future__ import annotations

import math
import threading
import time

WATCHED_BURST = 0.002
"""Sleep only when this far ahead of the pacing target [s], while a viewer
watches."""
UNWATCHED_BURST = 0.02
"""…and this far while nobody watches [s] (:meth:`Pacer.set_burst`)."""
MAX_LATENESS = 0.1
"""Lateness above this is forgiven (re-anchor the pacing clock) [s]."""
RTF_WINDOW = 0.5
"""Wall-clock window over which the real-time factor is measured [s]."""
MAX_SLEEP = 0.05
"""Longest single sleep [s]: the loop wakes at least this often to run commands
(and a factor a request set cannot make it sleep for an age)."""
MIN_FACTOR = 0.01
"""Slowest pacing accepted besides 0 (as fast as possible)."""
MAX_FACTOR = 100.0
"""Fastest pacing accepted."""


def check_factor(factor: object) -> float:
    """``factor`` as a float if it is 0 or in [MIN_FACTOR, MAX_FACTOR]; else a
    ValueError naming the valid range."""
    if not (
        isinstance(factor, int | float)
        and not isinstance(factor, bool)
        and math.isfinite(factor)
        and (factor == 0 or MIN_FACTOR <= factor <= MAX_FACTOR)
    ):
        raise ValueError(
            f"realtime_factor must be 0 (as fast as possible) or a number in "
            f"[{MIN_FACTOR:g}, {MAX_FACTOR:g}], got {factor!r}"
        )
    return float(factor)


class Pacer:
    """Keeps simulated time at ``target`` × wall time; measures the real rate.

    ``wake``: an event whose setting ends a sleep early (the command queue's);
    it stays set until its owner clears it.
    """

    def __init__(self, target: float, wake: threading.Event | None = None) -> None:
        self.target = float(target)
        self.measured = 0.0
        """Simulated seconds per wall second over the last RTF_WINDOW."""
        self.burst = WATCHED_BURST
        """How far ahead of the wall clock [s] the loop runs before it sleeps."""
        self._wake = wake if wake is not None else threading.Event()
        self._mark = (time.monotonic(), 0.0)
        self._anchor = (time.monotonic(), 0.0)

    def set_burst(self, seconds: float) -> None:
        """Run this far ahead [s] before sleeping (WATCHED_BURST, UNWATCHED_BURST)."""
        if not (math.isfinite(seconds) and 0 <= seconds <= MAX_SLEEP):
            raise ValueError(f"burst must be in [0, {MAX_SLEEP}] s, got {seconds!r}")
        self.burst = float(seconds)

    def reanchor(self, sim_time: float) -> None:
        """Pace from here (after a pause, a reset, a new target), keeping the lead
        the loop has run ahead of the wall clock: forgiving it on every re-anchor
        let a script that set the factor 300 times a second run the lab at 3 ×."""
        self.set_target(self.target, sim_time)

    def set_target(self, factor: float, sim_time: float) -> None:
        """A new real-time factor from ``sim_time`` on, re-anchored there; the lead
        (as it was run, at the old factor) is kept: 0 when behind, unpaced,
        or after a jump back (a reset)."""
        lead = max(0.0, self._ahead(sim_time)) if self.target > 0 else 0.0
        self.target = float(factor)
        self._anchor = (time.monotonic() + lead, sim_time)

    def _ahead(self, sim_time: float) -> float:
        """How far [wall s] ``sim_time`` is ahead of the wall clock at the current
        anchor (negative: behind); only while paced (``target`` > 0)."""
        wall0, sim0 = self._anchor
        return (sim_time - sim0) / self.target - (time.monotonic() - wall0)

    def pace(self, sim_time: float) -> bool:
        """Sleep until the wall clock has caught up with ``sim_time`` once the loop
        is a burst ahead (or until ``wake`` is set). True when it was a burst
        ahead: the caller serves its commands and asks again before the next
        tick (woken early, it may still be ahead; ticking on after each wake let
        a stream of commands run the lab at several times real time)."""
        if self.target <= 0:
            self.measure(sim_time)
            return False
        ahead = self._ahead(sim_time)
        if ahead > self.burst:
            # the real-time factor is measured at the end of a burst, the same
            # phase of the pacing each time: measured mid-burst, a 0.5 s window
            # would be off by up to burst / 0.5 s (4 % at 20 ms)
            self.measure(sim_time)
            self._wake.wait(min(ahead, MAX_SLEEP))
            return True
        if ahead < 0:  # behind: no bursts, the loop runs on
            self.measure(sim_time)
            if ahead < -MAX_LATENESS:
                self.reanchor(sim_time)
        return False

    def measure(self, sim_time: float) -> None:
        now = time.monotonic()
        wall, sim = self._mark
        if now - wall >= RTF_WINDOW:
            self.measured = max(0.0, (sim_time - sim) / (now - wall))
            self._mark = (now, sim_time)
