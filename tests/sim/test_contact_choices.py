"""The contact configurations the lab offers: a way back after every switch, supports
that carry load, and a short list ranked by each configuration's optimal H.

Real MuJoCo, Pinocchio and piqp, unpaced; every switch is requested as the GUI's
buttons and ``POST /api/contacts/switch`` do (``SwitchContacts`` runs
``start_contact_switch``), and the configurations are read as ``GET /api/contacts``
reads them.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.core.errors import CommandError
from server.sim.commands import GetContactState, SwitchContacts
from server.sim.contacts import MAX_OFFERED, carries_load
from server.sim.loop import Simulation
from server.sim.values import ContactState
from tests.sim_helpers import run_for, scenario_sim

STAND = 20.0
"""Simulated seconds the robot must stand after coming back [s]."""
SPOT_TOLERANCE = 0.02
"""A foot put back down lands this close to where it left the floor [m]."""


def offered(sim: Simulation) -> ContactState:
    return sim.run(GetContactState())


def switch_and_wait(sim: Simulation, configuration: tuple[str, ...]) -> None:
    """Press the button of ``configuration`` (it must be offered and enabled) and
    run until the switch, and any putting down before it, is over."""
    state = offered(sim)
    entry = next(
        (c for c in state.configurations if set(c.configuration) == set(configuration)),
        None,
    )
    listed = [c.configuration for c in state.configurations]
    assert entry is not None, f"{configuration} not offered: {listed}"
    assert entry.reachable, entry.reason
    sim.run(SwitchContacts(configuration))
    for _ in range(80):  # at most 40 s
        run_for(sim, 0.5)
        if sim.balance_controller.switch is None and not offered(sim).touchdown:
            break
    assert set(sim.balance_controller.balancing) == set(configuration)


@pytest.fixture
def after_the_script() -> tuple[Simulation, np.ndarray]:
    """contact_switching run until its last switch is done and 1 s more (on the
    left foot and the right hand), and where the right foot stood before that
    switch lifted it."""
    sim = scenario_sim("contact_switching")
    run_for(sim, 16.5)
    spot = sim.dynamics.frame_position("right_foot").copy()
    ctrl = sim.balance_controller
    run_for(sim, 1.0)  # the switch has started (17 s)
    while ctrl.switch is not None and sim.data.time < 30.0:
        run_for(sim, 0.5)
    run_for(sim, 1.0)
    assert ctrl.balancing == ("left_foot", "right_hand")
    assert ctrl.switch is None
    return sim, spot


@pytest.mark.slow
def test_left_foot_only_then_back_to_both_feet(after_the_script) -> None:
    sim, spot = after_the_script
    switch_and_wait(sim, ("left_foot",))
    state = offered(sim)
    # the way back of that switch comes first: the hand back onto the wall
    assert set(state.configurations[1].configuration) == {"left_foot", "right_hand"}
    both = next(
        c
        for c in state.configurations
        if set(c.configuration) == {"left_foot", "right_foot"}
    )
    print(
        "after 'left foot':",
        [(c.configuration, c.touchdown) for c in state.configurations],
    )
    switch_and_wait(sim, ("left_foot", "right_foot"))
    assert both.touchdown in ((), ("right_foot",))
    run_for(sim, STAND)
    assert sim.balance_controller.balancing == ("left_foot", "right_foot")
    foot = sim.dynamics.frame_position("right_foot")
    print(f"right foot back at {foot.round(3)}, left at {spot.round(3)}")
    assert np.linalg.norm(foot[:2] - spot[:2]) < SPOT_TOLERANCE
    # both feet carry the weight again
    weight = sim.dynamics.mass * sim.dynamics.gravity_acceleration
    fz = {n: w[2] for n, w in sim.snapshot.foot_wrenches.items()}
    assert fz["right_foot"] > 0.25 * weight and fz["left_foot"] > 0.25 * weight, fz


@pytest.mark.slow
def test_back_to_both_feet_through_the_wall_hand(after_the_script) -> None:
    sim, spot = after_the_script
    switch_and_wait(sim, ("left_foot", "right_foot", "right_hand"))
    state = offered(sim)
    assert set(state.configurations[1].configuration) == {"left_foot", "right_hand"}
    switch_and_wait(sim, ("left_foot", "right_foot"))
    run_for(sim, STAND)
    assert sim.balance_controller.balancing == ("left_foot", "right_foot")
    foot = sim.dynamics.frame_position("right_foot")
    assert np.linalg.norm(foot[:2] - spot[:2]) < SPOT_TOLERANCE


@pytest.mark.slow
def test_a_lifted_foot_is_put_back_down_where_it_left_the_floor() -> None:
    """Standing: left foot only, lift the right foot 5 cm and aside, then the list's
    *Put right foot down*: the foot goes back to its spot and both feet balance."""
    sim = scenario_sim("standing")
    run_for(sim, 0.5)
    spot = sim.dynamics.frame_position("right_foot").copy()
    switch_and_wait(sim, ("left_foot",))
    sim.move_end_effector("right_foot", spot + (0.05, -0.03, 0.05), 2.0)
    run_for(sim, 3.0)
    assert "right_foot" not in sim.contacts.in_contact(sim.step_count)
    state = offered(sim)
    back = next(
        c
        for c in state.configurations
        if c.configuration == state.configurations[1].configuration
    )
    assert set(back.configuration) == {"left_foot", "right_foot"}
    assert back.touchdown == ("right_foot",)
    switch_and_wait(sim, ("left_foot", "right_foot"))
    run_for(sim, STAND)
    foot = sim.dynamics.frame_position("right_foot")
    assert np.linalg.norm(foot[:2] - spot[:2]) < SPOT_TOLERANCE
    assert abs(foot[2] - spot[2]) < 0.005


def test_supports_are_only_surfaces_that_carry_load() -> None:
    """The floor and a fixed wall carry load; the sliding table and the carried
    box never do."""
    for name, expected in (
        ("table_push", {"floor": True, "table_geom": False}),
        ("contact_switching", {"floor": True, "wall": True}),
        ("box_carry", {"box_geom": False}),
    ):
        model = scenario_sim(name).model
        for geom, carries in expected.items():
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
            assert gid >= 0, (name, geom)
            assert carries_load(model, gid) is carries, (name, geom)


@pytest.mark.slow
def test_the_pushed_table_is_never_offered_as_a_support() -> None:
    sim = scenario_sim("table_push")
    run_for(sim, 8.0)  # the hands push the table
    state = offered(sim)
    assert {"left_hand", "right_hand"} <= set(state.in_contact)
    for c in state.configurations:
        assert not {"left_hand", "right_hand"} & set(c.configuration), c
    with pytest.raises(CommandError, match="free object") as err:
        sim.run(SwitchContacts(("left_foot", "right_foot", "right_hand")))
    print(err.value)
    assert sim.balance_controller.switch is None
    assert sim.balance_controller.balancing == ("left_foot", "right_foot")


FEET = {"left_foot", "right_foot"}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "at", "first"),
    [
        ("standing", 1.0, []),
        ("table_push", 16.0, []),
        # after Υ_ffh -> Υ_fh: the way back (Υ_ffh), then the way home (Υ_ff)
        ("contact_switching", 30.0, [FEET | {"right_hand"}, FEET]),
    ],
)
def test_the_list_is_short_ranked_by_optimal_h_and_balanceable(
    name: str, at: float, first: list[set[str]]
) -> None:
    sim = scenario_sim(name)
    run_for(sim, at)
    state = offered(sim)
    active, *others = state.configurations
    assert set(active.configuration) == set(state.active)
    assert len(others) <= MAX_OFFERED
    print(name, [(c.configuration, c.optimal_potential) for c in others])
    assert [set(c.configuration) for c in others[: len(first)]] == first
    values = [c.optimal_potential for c in others]
    assert all(v is not None and math.isfinite(v) for v in values)
    ranked = values[len(first) :]
    assert ranked == sorted(ranked)
    # what is left out is worse or cannot balance: recompute each optimum
    ctrl = sim.balance_controller
    w_int = ctrl.potential.interaction_wrench_at_origin
    listed = {frozenset(c.configuration) for c in state.configurations}
    com = sim.snapshot.com[:2]
    for combo, cand in ctrl.candidates.items():
        if frozenset(combo) in listed:
            continue
        cand.update_interaction_wrench_at_origin(w_int)
        best = cand.argmin(com)
        assert not best.feasible or (
            len(others) == MAX_OFFERED and best.potential >= ranked[-1] * 0.999
        ), (combo, best.potential, values)


@pytest.mark.slow
def test_from_outside_the_table_is_no_support_and_the_list_shows_h() -> None:
    """The real server as a process: GET /api/contacts during the table push lists
    no hand on the sliding table, each entry with its best H, and a switch onto it
    is a 422 that says why and changes nothing."""
    import time

    import httpx

    from benchmarks.lab_process import LabProcess

    with LabProcess("--scenario", "table_push", "--realtime-factor", "2") as lab:
        client = httpx.Client(base_url=lab.api_url, timeout=60.0)
        deadline = time.monotonic() + 120.0
        while client.get("/api/state").json()["time"] < 7.0:  # hands on the table
            assert time.monotonic() < deadline, "too slow to reach the push"
            time.sleep(0.2)
        client.post("/api/pause")
        state = client.get("/api/contacts").json()
        assert {"left_hand", "right_hand"} <= set(state["in_contact"])
        entries = state["configurations"]
        assert 1 < len(entries) <= 1 + MAX_OFFERED
        for entry in entries:
            assert not {"left_hand", "right_hand"} & set(entry["configuration"])
            assert math.isfinite(entry["optimal_potential"])
        reply = client.post(
            "/api/contacts/switch",
            json={"configuration": ["left_foot", "right_foot", "left_hand"]},
        )
        assert reply.status_code == 422, reply.text
        assert "free object" in reply.json()["detail"]
        assert client.get("/api/contacts").json()["switch"] is None
        assert client.get("/api/state").json()["controller"]["balancing"] == [
            "left_foot",
            "right_foot",
        ]
        client.close()


def test_the_panel_shows_each_offered_configuration_with_its_best_h() -> None:
    from server.sim.values import Candidate
    from server.view.panel.scenario_text import configuration_label, contacts_html

    state = ContactState(
        ("left_foot", "right_hand"),
        ("left_foot",),
        ("right_hand", "right_foot"),
        None,
        (
            Candidate(("left_foot",), False, "active configuration", 0.04, None, 0.04),
            Candidate(
                ("left_foot", "right_foot"),
                True,
                None,
                0.1,
                (0.0, 0.0),
                0.0771,
                ("right_foot",),
            ),
            Candidate(("left_foot", "right_hand"), True, None, 0.4, (0.0, 0.05), 0.391),
        ),
    )
    html = contacts_html(state, list(state.configurations[1:]))
    assert "H = 0.0771" in html and "H = 0.391" in html
    assert "puts right foot down first" in html
    label = configuration_label(("left_foot", "right_foot"), ("right_foot",))
    assert label == "Put right foot down: left foot + right foot"
