"""The optimized controller tick against the paper's equations written plainly.

The tick (server/control/balance_controller.py) is written for speed: preallocated
buffers, scalar arithmetic for 3-vectors, stacked Jacobians, the QP in the null space
of eq. (5). Oracles here recompute one tick from the same state with the formulas as
the paper and ref. [5] state them — the interaction compliances, F_c of eq. (15),
w_des of eq. (5), torques of eq. (7) with an explicitly built null-space projector
— and a full-space piqp solve of eq. (4)–(6) with its equality constraint.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import piqp
import pytest

from server.control.interaction_compliance import SENSOR_TIME_CONSTANT, SHARE_RATE
from server.control.torque_mapping import PROJECTOR_PERIOD
from server.control.wrench_qp import ContactConstraint, WrenchDistributionQP
from server.core.constants import STANDARD_GRAVITY
from server.robot.model_loading import load_models
from server.scenarios.loading import load_scenario
from server.sim.loop import Simulation

TORQUE_TOLERANCE = 1e-8  # [N·m] same numbers, other operation order: round-off only
WRENCH_TOLERANCE = 1e-9  # [N, N·m]
QP_TOLERANCE = 1e-4  # [N, N·m] two interior-point solves at eps_abs 1e-8 on ~1e3 N


def plain_tick(
    ctrl, q: np.ndarray, v: np.ndarray, before: dict
) -> dict[str, np.ndarray]:
    """F_int, F_c, w_des and τ of one tick from the equations (after compute);
    ``before``: the compliances' yield offsets and F/T filters before the tick,
    and each end-effector's F/T reading of the tick."""
    g, dyn = ctrl.gains, ctrl.dyn
    com, com_vel = dyn.com.copy(), dyn.com_velocity.copy()
    f_int = []
    w_int_at_com = np.zeros(6)
    dt = ctrl.compliances.dt
    alpha = dt / (SENSOR_TIME_CONSTANT + dt)
    beta = g.measured_interaction
    step = SHARE_RATE * dt
    for name in ctrl.interacting:
        ee = ctrl.ee[name]
        target = ee.target_position + before["offsets"].get(name, np.zeros(3))
        p = dyn.frame_position(name)
        twist = dyn.frame_jacobian(name) @ v
        rot_err = pin.log3(ee.target_rotation @ dyn.frame_rotation(name).T)
        f_cmd = np.concatenate(
            [
                g.hand_stiffness * (target - p) - g.hand_damping * twist[:3],
                g.hand_rot_stiffness * rot_err - g.hand_rot_damping * twist[3:],
            ]
        )
        f = -f_cmd  # on the robot, for eq. (7)
        f_int.append(f)
        # the law's: (1 − b)(−F_cmd) + b (filtered F/T reading), b moving
        # towards β while the limb gives way and touches nothing, else to 0
        yielding = name in before["offsets"] and name not in ctrl.compliances.touching
        goal = beta if yielding else 0.0
        b = before["shares"].get(name, goal)
        b += np.clip(goal - b, -step, step)
        reading = before["readings"][name]
        last = before["filtered"].get(name, reading)
        f_law = (1 - b) * f + b * (last + alpha * (reading - last))
        w_int_at_com += np.concatenate(
            [f_law[:3], f_law[3:] + np.cross(p - com, f_law[:3])]
        )
    pot = ctrl.potential
    _, grad, feasible = pot.evaluate(com[:2])
    assert feasible and ctrl.mode == "giwc" and ctrl.switch is None
    f_xy = -ctrl.k_b * grad - g.com_damping_xy * com_vel[:2]  # eq. (15)
    if np.linalg.norm(f_xy) > g.max_com_force_xy:
        f_xy *= g.max_com_force_xy / np.linalg.norm(f_xy)
    rot_hip = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    f_c = np.concatenate(
        [
            f_xy,
            [
                g.com_stiffness_z * (ctrl.com_desired[2] - com[2])
                - g.com_damping_z * com_vel[2]
            ],
            np.array([g.orientation_stiffness] * 2 + [g.yaw_stiffness])
            * pin.log3(ctrl.rot_desired @ rot_hip.T)
            - np.array([g.orientation_damping] * 2 + [g.yaw_damping])
            * (rot_hip @ v[3:6]),
        ]
    )
    w_des = f_c - w_int_at_com + np.array([0, 0, ctrl.mass * ctrl.gravity, 0, 0, 0])
    forces = np.array([ctrl.info()["contact_wrenches"][n] for n in ctrl.balancing])
    jbar = np.vstack(
        [dyn.joint_jacobian_com_coordinates(n) for n in ctrl.balancing]
        + [dyn.joint_jacobian_com_coordinates(n) for n in ctrl.interacting]
    )
    wrenches = np.concatenate([np.ravel(forces)] + f_int)
    tau0 = g.posture_stiffness * (ctrl.q_ref - q[7:]) - g.posture_damping * v[6:]
    null = np.eye(jbar.shape[1]) - jbar.T @ np.linalg.solve(
        jbar @ jbar.T + 1e-6 * np.eye(jbar.shape[0]), jbar
    )
    tau = -jbar.T @ wrenches + null @ tau0 - g.joint_damping * v[6:]  # eq. (7)
    tau = np.clip(tau, -ctrl.effort_limits, ctrl.effort_limits)
    return {"f_int": np.array(f_int), "f_c": f_c, "w_des": w_des, "tau": tau}


@pytest.fixture(scope="module", params=["2 contacts", "3 contacts"])
def sim(request) -> Simulation:
    spec = load_scenario("contact_switching")
    sim = Simulation(load_models(spec.variant, spec.objects), 0.0, spec)
    ctrl = sim.balance_controller
    # the measured-wrench law and the yield on, so that the oracle covers them
    sim.configure_controller(
        None, {"measured_interaction": 1.0, "arm_yield_force": 100.0}
    )
    if request.param == "2 contacts":
        sim.step(2000)  # the right hand moving to the wall: compliance forces
    else:
        while ctrl.switch is not None or len(ctrl.balancing) < 3:
            sim.step(100)
        sim.step(200)
    return sim


def test_tick_matches_the_equations(sim: Simulation) -> None:
    ctrl = sim.balance_controller
    q, v = sim.measured_state()
    sim.map.q_pin(sim.data.qpos, q)
    sim.map.v_pin(sim.data.qpos, sim.data.qvel, v)
    ctrl.torque_map.ticks_since_projector = PROJECTOR_PERIOD  # P of this state
    comp = ctrl.compliances
    readings = {}
    for name in ctrl.interacting:
        readings[name] = np.zeros(6)
        sim.monitor.external_wrench(name, readings[name])
    before = {
        "offsets": {n: o.copy() for n, o in comp.offsets.items()},
        "filtered": {n: f.copy() for n, f in comp.filtered.items()},
        "readings": readings,
        "shares": dict(comp.shares),
    }
    tau = ctrl.compute(q, v).copy()
    assert ctrl.info()["qp_status"] == "ok"
    plain = plain_tick(ctrl, q, v, before)
    k = len(ctrl.interacting)
    assert k >= 1
    assert ctrl.gains.measured_interaction > 0 and comp.sensor is not None
    assert (
        np.abs(ctrl.compliances.wrenches[:k] - plain["f_int"]).max() < WRENCH_TOLERANCE
    )
    assert np.abs(ctrl.com_wrench - plain["f_c"]).max() < WRENCH_TOLERANCE
    assert np.abs(ctrl.desired_contact_wrench - plain["w_des"]).max() < WRENCH_TOLERANCE
    assert np.abs(tau - plain["tau"]).max() < TORQUE_TOLERANCE


def full_space_qp(qp: WrenchDistributionQP, com, w_des, shares) -> np.ndarray:
    """Eq. (4)-(6) as written: x = F, the equality (5) at the CoM, c = −Q F_def."""
    grasp = qp.grasp_matrix(com).copy()
    q_diag = qp.weights_diagonal / np.repeat(shares, 6) ** 2
    rows = [
        np.kron(np.eye(len(shares))[k], c.a_world) for k, c in enumerate(qp.contacts)
    ]
    g = np.vstack(rows)
    h = np.concatenate([c.b * s for c, s in zip(qp.contacts, shares, strict=True)])
    q_inv_gt = grasp.T / q_diag[:, None]
    f_def = q_inv_gt @ np.linalg.solve(grasp @ q_inv_gt, w_des)
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.setup(
        np.diag(q_diag), -q_diag * f_def, grasp, w_des, g, np.full(len(h), -np.inf), h
    )
    assert solver.solve() == piqp.PIQP_SOLVED
    return solver.result.x


@pytest.mark.parametrize("seed", range(6))
def test_null_space_qp_is_the_full_space_qp(seed: int) -> None:
    from tests.control.test_wrench_qp import feet, wall_hand

    rng = np.random.default_rng(seed)
    contacts = feet() + ([wall_hand()] if seed % 2 else [])
    qp = WrenchDistributionQP()
    qp.set_contacts(
        [ContactConstraint(c.name, c.position, *c.hrep_world_axes) for c in contacts]
    )
    shares = np.ones(len(contacts))
    if seed >= 4:  # weights and sets scaled as while switching contacts
        shares = rng.uniform(0.3, 1.0, len(contacts))
        qp.set_shares(shares)
    com = np.array([0.0, 0.0, 0.9]) + rng.uniform(-0.02, 0.02, 3)
    w_des = np.array([0.0, 0.0, 90.0 * STANDARD_GRAVITY, 0.0, 0.0, 0.0])
    w_des[:2] += rng.uniform(-40, 40, 2)
    w_des[3:] += rng.uniform(-10, 10, 3)
    result = qp.solve(com, w_des)
    assert result.status == "ok"
    expected = full_space_qp(qp, com, w_des, shares)
    assert np.abs(result.forces.ravel() - expected).max() < QP_TOLERANCE


def test_active_set_shortcut_is_the_qp_optimum() -> None:
    """1 kHz-like sequences: most ticks reuse the last active set (no piqp call);
    every answer matches a fresh full-space solve of eq. (4)-(6)."""
    from tests.control.test_wrench_qp import feet, wall_hand

    rng = np.random.default_rng(11)
    for contacts in (feet(), [*feet(), wall_hand()]):
        qp = WrenchDistributionQP()
        qp.set_contacts(
            [
                ContactConstraint(c.name, c.position, *c.hrep_world_axes)
                for c in contacts
            ]
        )
        shares = np.ones(len(contacts))
        com = np.array([0.02, 0.0, 0.9])
        w_des = np.array([-20.0, 0.0, 90.0 * STANDARD_GRAVITY, 0.0, 2.0, 0.0])
        reused = 0
        for tick in range(150):
            com += rng.normal(0.0, 1e-4, 3)  # a slowly drifting state
            w_des += np.concatenate([rng.normal(0, 0.2, 3), rng.normal(0, 0.02, 3)])
            if tick == 100:  # weights and sets change as while switching
                shares = np.linspace(1.0, 0.6, len(contacts))
                qp.set_shares(shares)
            result = qp.solve(com, w_des)
            assert result.status == "ok", (tick, len(contacts))
            reused += result.iterations == 0
            expected = full_space_qp(qp, com, w_des, shares)
            assert np.abs(result.forces.ravel() - expected).max() < QP_TOLERANCE
        assert reused > 100, reused  # the shortcut is actually taken
