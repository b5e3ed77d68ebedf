"""The controller's typed diagnostics, its errors, and the modules the view and the
API import without Pinocchio or piqp."""

from __future__ import annotations

import dataclasses
import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.control.balance_controller import BalanceController
from server.control.com_law import gradient_gain
from server.control.config import MODES, BalanceGains, EndEffector
from server.control.diagnostics import ControllerDiagnostics
from server.core.errors import BalanceLabError, ControlError
from server.robot.dynamics import RobotDynamics
from server.robot.model_loading import RobotModels, start_configuration
from server.robot.state_mapping import StateMap

KEYS = (
    "mode balancing interacting potential margin feasible qp_status slack_norm "
    "qp_iterations tick_us dynamics_us potential_us qp_us torques_us com_force "
    "com_desired k_b contact_wrenches switch candidate_potentials "
    "interaction_wrenches law_interaction_wrenches actuation_aware normal_force_caps "
    "limb_torque_ratios"
).split()
"""The keys the panel, the API and the plots read, in the order they were built."""


@pytest.fixture
def ctrl(models: RobotModels) -> BalanceController:
    """A controller on the robot's own models, no simulation: one stance held."""
    config = models.config
    dyn = RobotDynamics(models.pin_model, config.end_effector_names())
    state_map = StateMap(models.mj_model, models.pin_model)
    limits = models.mj_model.actuator_ctrlrange[state_map.mj_actuator, 1]
    ctrl = BalanceController(
        dyn,
        state_map.joint_names,
        [EndEffector(e.name, e.half_extents, e.kind) for e in config.end_effectors],
        limits,
    )
    q = start_configuration(config, models.pin_model)
    ctrl.reset(q, config.end_effector_names("foot"), config.end_effector_names("hand"))
    ctrl.q0 = q  # type: ignore[attr-defined]
    return ctrl


def tick(ctrl: BalanceController) -> None:
    ctrl.compute(ctrl.q0, np.zeros(ctrl.dyn.nv))  # type: ignore[attr-defined]


def test_one_field_per_key_and_the_same_dict(ctrl: BalanceController) -> None:
    assert [f.name for f in dataclasses.fields(ControllerDiagnostics)] == KEYS
    before = ctrl.diagnostics()
    assert not before.ticked and before.as_json() == {"mode": "giwc"}
    tick(ctrl)
    diag = ctrl.diagnostics()
    assert diag.ticked and ctrl.diagnostics() is diag  # cached until the next tick
    info = ctrl.info()
    assert info == diag.as_json() and ctrl.info() is info
    assert list(info) == KEYS
    json.dumps(info, allow_nan=True)  # JSON-ready
    assert diag.balancing == ("left_foot", "right_foot")
    assert diag.interacting == ("left_hand", "right_hand")
    assert diag.com_force == tuple(ctrl.com_wrench.tolist())
    assert set(diag.contact_wrenches or {}) == set(diag.balancing)
    assert diag.qp_status == "ok" and diag.feasible and diag.switch is None
    assert diag.com_desired is None  # giwc mode
    assert pickle.loads(pickle.dumps(diag)) == diag  # crosses process boundaries
    with pytest.raises(dataclasses.FrozenInstanceError):
        diag.mode = "com_compliance"  # type: ignore[misc]
    tick(ctrl)
    assert ctrl.diagnostics() is not diag


def test_a_failed_tick_is_reported(ctrl: BalanceController) -> None:
    tick(ctrl)
    with pytest.raises(ValueError):  # a configuration of the wrong size
        ctrl.compute(np.zeros(3), np.zeros(ctrl.dyn.nv))
    assert ctrl.info() == {"mode": "giwc", "qp_status": "error"}
    assert not ctrl.diagnostics().ticked


def test_the_tick_wrenches_are_read_only(ctrl: BalanceController) -> None:
    tick(ctrl)
    w_des = ctrl.desired_contact_wrench
    assert w_des[2] == pytest.approx(ctrl.weight, rel=0.05)  # standing still
    with pytest.raises(ValueError):
        w_des[2] = 0.0
    with pytest.raises(ValueError):
        ctrl.com_wrench[0] = 0.0


def test_refused_requests_raise_control_error(ctrl: BalanceController) -> None:
    with pytest.raises(ControlError, match="Unknown controller mode 'x'; valid"):
        ctrl.set_mode("x")
    with pytest.raises(ControlError, match="Unknown gain"):
        ctrl.set_gains({"nope": 1.0})
    with pytest.raises(ControlError, match=r"Gain 'hand_damping' must be"):
        BalanceGains().updated({"hand_damping": -1.0})
    with pytest.raises(ControlError, match="Unknown end-effector"):
        ctrl.set_contact_configuration(["left_foot", "tail"], [])
    with pytest.raises(ControlError, match="Already balancing"):
        ctrl.start_switch(ctrl.balancing, ctrl.potential, ctrl.contacts, 0.001)
    ctrl.ee["left_hand"].target_position += (0.05, 0.0, 0.0)  # a 30 N compliance
    tick(ctrl)
    hands = ("left_hand", "right_hand")
    contacts = ctrl.make_contacts(hands)
    w_int = ctrl.potential.interaction_wrench_at_origin
    with pytest.raises(ControlError, match="No CoM position balances"):
        ctrl.start_switch(hands, ctrl.potential_of(contacts), contacts, 0.001)
    assert ctrl.switch is None
    assert np.array_equal(ctrl.potential.interaction_wrench_at_origin, w_int)
    assert issubclass(ControlError, BalanceLabError)
    assert ctrl.mode == "giwc" and ctrl.balancing == ("left_foot", "right_foot")
    assert MODES == ("giwc", "com_compliance")


def test_view_and_api_modules_import_no_solver() -> None:
    """config and diagnostics are what the view and the API may import."""
    code = (
        "import sys\n"
        "import server.control.config, server.control.diagnostics\n"
        "heavy = [m for m in ('mujoco', 'pinocchio', 'piqp') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    root = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root)


def test_a_new_com_stiffness_gives_the_gain_computed_afresh(
    ctrl: BalanceController,
) -> None:
    """k_b (eq. 15) after a stiffness change is the one gradient_gain computes
    from scratch (the potential's curvature is kept between changes, not k_b), and
    a new stance's potential gets its own."""
    tick(ctrl)
    for stiffness in (800.0, 2200.0, 1500.0):
        ctrl.set_gains({"com_stiffness_xy": stiffness})
        assert ctrl.k_b == pytest.approx(
            gradient_gain(ctrl.potential, stiffness), rel=1e-12
        )
    ctrl.set_contact_configuration(["left_foot"], ["right_foot"])
    assert ctrl.k_b == pytest.approx(gradient_gain(ctrl.potential, 1500.0), rel=1e-12)
    ctrl.set_gains({"com_stiffness_xy": 700.0})
    assert ctrl.k_b == pytest.approx(gradient_gain(ctrl.potential, 700.0), rel=1e-12)
