"""The controller's soles are 90 % of the real ones (server/control/config.py,
``FOOT_CONTACT.sole_share``): the contact models it balances on, and the wrenches
its QP asks of the feet even while relaxed by a pull that puts the CoP on the heel."""

from __future__ import annotations

import numpy as np

from server.control.config import FOOT_CONTACT
from tests.sim_helpers import scenario_sim


def test_the_qp_keeps_the_cop_inside_the_margin() -> None:
    sim = scenario_sim("standing")
    ctrl = sim.balance_controller
    sim.step(300)
    shares = np.array(FOOT_CONTACT.sole_share)
    assert np.all(shares < 1.0)
    for contact in ctrl.contacts:
        real = np.array(ctrl.ee[contact.name].half_extents)
        assert np.allclose(contact.half_extents, shares * real), contact.name
    # −100 N at once on a hand: the QP is relaxed and the demanded CoP is pushed
    # against the heels for the first second
    sim.add_force("right_hand", (-100.0, 0.0, 0.0), source="test")
    relaxed, on_edge = 0, 0
    for _ in range(600):
        sim.step(1)
        relaxed += ctrl.last_qp_status == "relaxed"
        wrenches = ctrl.last_contact_wrenches()
        for contact in ctrl.contacts:
            rot = contact.rotation
            w = np.asarray(wrenches[contact.name])
            force, moment = rot.T @ w[:3], rot.T @ w[3:]  # contact axes
            cop = np.array([-moment[1], moment[0]]) / force[2]
            limit = np.array(contact.half_extents)
            assert np.all(np.abs(cop) <= limit + 1e-4), (contact.name, cop, limit)
            on_edge += bool(np.abs(cop[0]) > limit[0] - 1e-3)
    assert relaxed > 50 and on_edge > 50, (relaxed, on_edge)
