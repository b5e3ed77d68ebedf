"""The actuation-aware contact sets on TALOS (real Pinocchio, MuJoCo, piqp):
the limb's weight against Pinocchio's generalized gravity, the per-contact sets
against a whole-body LP over every joint torque, and the running QP within them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from server.control.com_law import gradient_gain
from server.control.stance import contact_models, limb_actuation
from server.polyhedra.linear_programs import solve_lp
from server.stability.balance_potential import BalancePotential
from server.stability.equilibrium_lp import static_equilibrium_lp
from server.stability.giwc import compute_giwc
from server.stability.wrenches import skew
from tests.sim_helpers import scenario_sim
from tests.stability.test_actuation import G, feet

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def standing():
    sim = scenario_sim("standing")
    sim.step(300)
    return sim


def test_limb_weight_is_pinocchios_generalized_gravity(standing) -> None:
    ctrl = standing.balance_controller
    dyn = ctrl.dyn
    gravity = pin.computeGeneralizedGravity(dyn.model, dyn.model.createData(), dyn.q)
    for name in ctrl.ee:
        idx = ctrl.limb_joints[name]
        limb = limb_actuation(dyn, name, idx, ctrl.effort_limits)
        np.testing.assert_allclose(
            limb.gravity_torque, gravity[6 + idx], atol=1e-9 * np.abs(gravity).max()
        )


def test_per_contact_sets_match_a_whole_body_lp(standing) -> None:
    """Static equilibrium under a push on the torso, two ways: the LP over the
    contact wrenches in their actuation-aware sets (eq. A2), and the LP over the
    contact wrenches and every joint torque with the floating base's equations
    g(q) = Sᵀτ + Σ J_kᵀ w_k + J_tᵀ f_t (Pinocchio), the limbs' |τ| bounded. Legs
    at 15 % of their limits, so that the joints decide some of the pushes."""
    ctrl = standing.balance_controller
    dyn, model = ctrl.dyn, ctrl.dyn.model
    data = model.createData()
    q = dyn.q.copy()
    feet = list(ctrl.balancing)
    share = 0.15
    limbs = {
        n: limb_actuation(dyn, n, ctrl.limb_joints[n], ctrl.effort_limits, share=share)
        for n in feet
    }
    actuated = contact_models(feet, dyn, ctrl.ee, {}, None, limbs)
    plain = contact_models(feet, dyn, ctrl.ee, {})
    gravity = pin.computeGeneralizedGravity(model, data, q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    torso = model.getFrameId("torso_2_link")
    torso_point = data.oMf[torso].translation.copy()
    jac_torso = pin.getFrameJacobian(model, data, torso, lwa)[:3]
    nv, n = model.nv, model.nv - 6
    # columns: contact wrenches (local, at the contact point), then τ
    k = len(feet)
    a_eq = np.zeros((nv, 6 * k + n))
    a_eq[6:, 6 * k :] = np.eye(n)
    for i, c in enumerate(plain):
        fid = model.getFrameId(c.name)
        jac = pin.getFrameJacobian(model, data, fid, lwa)
        offset = c.position - data.oMf[fid].translation
        to_origin = np.zeros((6, 6))  # local wrench at p -> world axes at the frame
        to_origin[:3, :3] = c.rotation
        to_origin[3:, 3:] = c.rotation
        to_origin[3:, :3] = skew(offset) @ c.rotation
        a_eq[:, 6 * i : 6 * i + 6] = jac.T @ to_origin
    rows = [c.hrep_local for c in plain]
    a_ub = np.zeros((sum(len(b) for _, b in rows), 6 * k + n))
    b_ub = np.concatenate([b for _, b in rows])
    r = 0
    for i, (a, b) in enumerate(rows):
        a_ub[r : r + len(b), 6 * i : 6 * i + 6] = a
        r += len(b)
    bounds = [(None, None)] * (6 * k) + [(None, None)] * n
    for name in feet:
        for j in ctrl.limb_joints[name]:
            limit = share * ctrl.effort_limits[j]
            bounds[6 * k + j] = (-limit, limit)
    rng = np.random.default_rng(5)
    changed = 0
    pushes = np.c_[rng.uniform(-260, 260, (60, 2)), rng.uniform(-150, 150, 60)]
    for force in pushes:
        w_int = np.r_[force, np.cross(torso_point, force)]
        per_contact = static_equilibrium_lp(
            actuated, dyn.mass, dyn.com, w_int, gravity=dyn.gravity_acceleration
        )
        whole_body = solve_lp(
            np.zeros(6 * k + n),
            A_ub=a_ub,
            b_ub=b_ub,
            A_eq=a_eq,
            b_eq=gravity - jac_torso.T @ force,
            bounds=bounds,
        )
        assert whole_body.status in (0, 2)
        assert per_contact.feasible == (whole_body.status == 0), force
        contact_only = static_equilibrium_lp(
            plain, dyn.mass, dyn.com, w_int, gravity=dyn.gravity_acceleration
        )
        changed += contact_only.feasible and not per_contact.feasible
    assert changed >= 3  # the joints, not the soles, refused some pushes


def test_the_running_qp_keeps_a_supporting_arm_within_its_set() -> None:
    """contact_switching with the actuation-aware sets, on the left foot and the
    right hand (Υ_fh, after the scenario's switches): every sampled tick's hand
    wrench satisfies its arm's rows, the arm stays below its limits, and eq. (7)
    asks the arm for what (A1) predicts, within the headroom the rows leave."""
    sim = scenario_sim("contact_switching")
    sim.step(300)
    sim.configure_controller(None, {}, True)
    ctrl = sim.balance_controller
    for _ in range(90):
        sim.step(500)
        if ctrl.balancing == ("left_foot", "right_hand") and ctrl.switch is None:
            break
    assert ctrl.balancing == ("left_foot", "right_hand")
    sim.step(1000)
    hand = next(c for c in ctrl.contacts if c.name == "right_hand")
    cap = hand.effective_max_normal_force
    assert cap is not None and 0.0 < cap < 60.0  # derived, not the tuned 60 N
    idx = ctrl.limb_joints["right_hand"]
    for _ in range(20):
        sim.step(100)
        assert sim.snapshot.status == "standing"
        wrench = ctrl.last_contact_wrenches()["right_hand"]
        used = next(c for c in ctrl.qp.contacts if c.name == "right_hand")
        excess = used.a_world @ wrench - used.b
        assert excess.max() <= 1e-3, (int(excess.argmax()), excess.max())
        ratio = ctrl.limb_torque_ratios(["right_hand"])["right_hand"]
        assert ratio < 1.0
        limb = limb_actuation(ctrl.dyn, "right_hand", idx, ctrl.effort_limits)
        predicted = limb.torques(wrench)
        assert np.all(
            np.abs(ctrl.tau[idx] - predicted) <= 0.15 * ctrl.effort_limits[idx] + 0.5
        )


def test_the_gradient_gain_ignores_the_current_load() -> None:
    """k_b (eq. 15) is set at the optimum of H *without* interaction, whatever
    load the potential carries when it is computed (the actuation refresh rebuilds
    the potential under a hand pull): by finite differences of H there."""
    mass = 60.0
    pot = BalancePotential(compute_giwc(feet(), method="fast"), mass, gravity=G)
    stiffness = 1500.0
    unloaded = gradient_gain(pot, stiffness)
    optimum = pot.argmin().com_xy
    step = 1e-4
    hess = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            e_i, e_j = np.eye(2)[i] * step, np.eye(2)[j] * step
            hess[i, j] = (
                pot.evaluate(optimum + e_i + e_j).value
                - pot.evaluate(optimum + e_i - e_j).value
                - pot.evaluate(optimum - e_i + e_j).value
                + pot.evaluate(optimum - e_i - e_j).value
            ) / (4 * step**2)
    assert unloaded == pytest.approx(stiffness / np.linalg.eigvalsh(hess)[-1], rel=1e-3)
    load = np.array([-60.0, 0.0, 0.0, 0.0, -55.0, -39.0])
    pot.update_interaction_wrench_at_origin(load)
    assert gradient_gain(pot, stiffness) == pytest.approx(unloaded, rel=1e-9)
    np.testing.assert_array_equal(pot.interaction_wrench_at_origin, load)
