"""The automatic contact choice (issue 13, point 5; server/sim/contacts.py), on
the ``auto_contacts`` scenario headless: real MuJoCo, Pinocchio and piqp."""

from __future__ import annotations

import re

import pytest

from server.scenarios.loading import parse_scenario
from server.scenarios.validation import ScenarioError
from server.sim.contacts import AUTO_DWELL, AUTO_HYSTERESIS, AUTO_REST
from tests.sim_helpers import scenario_sim

FEET = {"left_foot", "right_foot"}


def test_it_switches_back_to_the_feet_for_a_stated_reason() -> None:
    """The script puts the hand on the wall and switches to feet + hand; the
    automatic choice waits for the switch to end, then AUTO_REST and AUTO_DWELL,
    and starts Algorithm 1 back to the feet (their optimal H is far lower); it
    never lifts a foot, never starts while a switch runs, and TALOS stands."""
    sim = scenario_sim("auto_contacts")
    ctrl, tracker = sim.balance_controller, sim.contacts
    assert tracker.auto
    scripted_end = None
    auto_start = None
    seen = []
    while sim.data.time < 26.0:
        sim.step(100)
        if auto_start is not None and ctrl.switch is None:
            break  # the automatic switch is done
        assert sim.snapshot.status == "standing", sim.snapshot.fall_reason
        assert FEET <= set(ctrl.balancing)
        seen.append(tuple(ctrl.balancing))
        if scripted_end is None and len(ctrl.balancing) == 3 and ctrl.switch is None:
            scripted_end = sim.data.time
        if auto_start is None and tracker.auto_reason is not None:
            auto_start = sim.data.time
            assert ctrl.switch is not None  # it started Algorithm 1 at once
    assert scripted_end is not None and auto_start is not None
    assert auto_start >= scripted_end + AUTO_REST + AUTO_DWELL - 0.3
    assert set(ctrl.balancing) == FEET and ctrl.switch is None
    best, current = (
        float(x)
        for x in re.search(
            r"left_foot\+right_foot ([\d.]+) < [\d.]+ × ([\d.]+) of ",
            tracker.auto_reason,
        ).groups()
    )
    assert best < (1.0 - AUTO_HYSTERESIS) * current
    state = tracker.contact_state(sim.step_count, ctrl.dyn.com[:2].copy())
    assert state.as_json()["auto_reason"] == tracker.auto_reason


def test_flags_must_be_booleans() -> None:
    raw = {"description": "x", "duration": 1.0, "controller": {"auto_contacts": 1}}
    with pytest.raises(ScenarioError, match="true or false"):
        parse_scenario("x", raw)
