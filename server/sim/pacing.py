"""Pacing of the simulation loop against the wall clock, and the measured
real-time factor.

Simulated time advances ``target`` times as fast as the wall clock (0 = as fast as
possible). The loop sleeps only when it is ahead by more than a couple of
milliseconds, and forgives lateness larger than 0.1 s instead of racing to catch
up.
"""

from __future__ import annotations

import math
import time

MAX_SLEEP_AHEAD = 0.002
"""Sleep only when this far ahead of the pacing target [s]."""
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
    """Keeps simulated time at ``target`` × wall time; measures the real rate."""

    def __init__(self, target: float) -> None:
        self.target = float(target)
        self.measured = 0.0
        """Simulated seconds per wall second over the last RTF_WINDOW."""
        self._mark = (time.monotonic(), 0.0)
        self._anchor = (time.monotonic(), 0.0)

    def reanchor(self, sim_time: float) -> None:
        """Pace from here (after a pause, a reset, a new target)."""
        self._anchor = (time.monotonic(), sim_time)

    def pace(self, sim_time: float) -> None:
        """Sleep until the wall clock has caught up with ``sim_time``."""
        self.measure(sim_time)
        if self.target <= 0:
            return
        wall0, sim0 = self._anchor
        ahead = (sim_time - sim0) / self.target - (time.monotonic() - wall0)
        if ahead > MAX_SLEEP_AHEAD:
            time.sleep(min(ahead, MAX_SLEEP))
        elif ahead < -MAX_LATENESS:
            self.reanchor(sim_time)

    def measure(self, sim_time: float) -> None:
        now = time.monotonic()
        wall, sim = self._mark
        if now - wall >= RTF_WINDOW:
            self.measured = max(0.0, (sim_time - sim) / (now - wall))
            self._mark = (now, sim_time)
