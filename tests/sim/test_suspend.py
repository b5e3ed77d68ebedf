"""An idle lab's loop (server/sim/loop.py ``suspend``): once ``suspend`` returns,
simulated time stands still — also when it is called while a tick is under way
(the loop unpaced, ticking all the time: before the fix, the tick in flight still
stepped and published, and the time read right after advanced)."""

from __future__ import annotations

import time

from tests.sim_helpers import scenario_sim


def test_time_stands_still_from_the_moment_suspend_returns() -> None:
    sim = scenario_sim("standing")  # unpaced: the loop thread never sleeps
    sim.start()
    try:
        for _ in range(20):
            time.sleep(0.02)
            sim.suspend()
            kept = sim.snapshot.time, sim.data.time
            time.sleep(0.03)
            assert (sim.snapshot.time, sim.data.time) == kept
            sim.resume()
        time.sleep(0.05)
        assert sim.data.time > kept[1]  # and it goes on after resume
    finally:
        sim.stop()
