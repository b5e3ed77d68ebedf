"""The end-effectors' F/T readings (server/sim/monitoring.py) against what is
known to act on them: the feet against MuJoCo's own contact forces summed at the
sole, a hand against the force applied to it (real MuJoCo, the running
controller)."""

from __future__ import annotations

import mujoco
import numpy as np

from tests.sim_helpers import scenario_sim


def contact_wrench(sim, name: str) -> np.ndarray:
    """Σ of the contact forces on ``name``'s link, at its site, world axes."""
    m, d = sim.scene.model, sim.scene.data
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    body, p = m.site_bodyid[site], d.site_xpos[site]
    wrench, local = np.zeros(6), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom[0]], m.geom_bodyid[c.geom[1]]
        if body not in (b1, b2):
            continue
        mujoco.mj_contactForce(m, d, i, local)
        # the force on geom 2's body, in the contact frame's rows
        f = c.frame.reshape(3, 3).T @ local[:3] * (1.0 if b2 == body else -1.0)
        wrench[:3] += f
        wrench[3:] += np.cross(c.pos - p, f)
    return wrench


def test_the_feet_read_the_ground_contact_forces() -> None:
    sim = scenario_sim("standing")
    sim.step(500)
    feet = sim.monitor.foot_wrenches()
    for foot in sim.feet:
        truth = contact_wrench(sim, foot)
        assert truth[2] > 300.0  # each foot carries about half the robot
        # the weight of the foot is removed, moment included (≈ 0.33 N·m about y)
        assert np.abs(feet[foot][:3] - truth[:3]).max() < 0.5, (feet[foot], truth)
        assert np.abs(feet[foot][3:] - truth[3:]).max() < 0.05, (feet[foot], truth)


def test_a_hand_reads_the_force_applied_to_it() -> None:
    sim = scenario_sim("standing")
    sim.configure_controller(None, {"measured_interaction": 1.0})
    sim.step(300)
    force = np.array([-40.0, 15.0, 20.0])
    sim.add_force("right_hand", tuple(force), source="test")
    sim.step(3000)  # the hand settles against its compliance
    m, d = sim.scene.model, sim.scene.data
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "right_hand")
    link = m.site_bodyid[site]
    lever = d.xpos[link] - d.site_xpos[site]  # applied at the link origin
    truth = np.concatenate([force, np.cross(lever, force)])
    reading = np.zeros(6)
    sim.monitor.external_wrench("right_hand", reading)
    assert np.abs(reading[:3] - truth[:3]).max() < 2.0, (reading, truth)
    assert np.abs(reading[3:] - truth[3:]).max() < 0.3, (reading, truth)
    # the arm holds 40 N: the law keeps the paper's −F_cmd (share 0) and keeps
    # no filter of a reading it does not use
    compliances = sim.balance_controller.compliances
    assert compliances.shares["right_hand"] == 0.0
    assert "right_hand" not in compliances.filtered
    # once the limb gives way (a yield under way), the filter starts from the
    # reading and follows it
    compliances.offsets["right_hand"] = np.zeros(3)
    sim.step(1)
    assert compliances.shares["right_hand"] > 0.0
    filtered = compliances.filtered["right_hand"]
    assert np.abs(filtered[:3] - truth[:3]).max() < 2.0, (filtered, truth)
