"""MuJoCo and Pinocchio, built from the same URDF, must describe the same robot.

Oracle: two independent dynamics engines. At random states (base moved and
rotated, random joint angles and velocities) total mass, CoM, mass matrix,
nonlinear effects and the end-effector Jacobians agree to 1e-9 (relative to the
largest entry of the quantity), after the velocity-coordinate change handled by
server/robot/state_mapping.py.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from server.robot.config import load_robot_config
from server.robot.model_loading import RobotModels
from server.robot.state_mapping import StateMap

# Both engines evaluate the same rigid-body algorithms in double precision; what is
# left is round-off (~1e-13 seen), so 1e-9 relative is a strict but safe bound.
RELATIVE_TOLERANCE = 1e-9
N_STATES = 12
END_EFFECTORS = load_robot_config().end_effector_names()


def random_states(
    models: RobotModels, count: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(20190211)
    model = models.pin_model
    lower = np.where(
        np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -1.0
    )
    upper = np.where(
        np.isfinite(model.upperPositionLimit), model.upperPositionLimit, 1.0
    )
    states = []
    for _ in range(count):
        q = pin.neutral(model)
        q[:3] = rng.uniform(-2.0, 2.0, 3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        q[7:] = rng.uniform(lower[7:], upper[7:])
        v = rng.normal(scale=1.0, size=model.nv)
        states.append((q, v))
    return states


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


@pytest.fixture(scope="module")
def pair(models: RobotModels):
    return models, StateMap(models.mj_model, models.pin_model)


@pytest.mark.parametrize("index", range(N_STATES))
def test_dynamics_agree(pair, index: int) -> None:
    models, smap = pair
    m, pm = models.mj_model, models.pin_model
    d, pd = mujoco.MjData(m), pm.createData()
    q, v = random_states(models, N_STATES)[index]
    smap.write_mj(q, v, d.qpos, d.qvel)
    mujoco.mj_forward(m, d)
    # the mapping round-trips
    assert rel_err(smap.q_pin(d.qpos), q) < RELATIVE_TOLERANCE
    assert rel_err(smap.v_pin(d.qpos, d.qvel), v) < RELATIVE_TOLERANCE

    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, models.config.base_link)
    assert (
        rel_err(
            np.array([m.body_subtreemass[base]]), np.array([pin.computeTotalMass(pm)])
        )
        < RELATIVE_TOLERANCE
    )
    assert (
        rel_err(d.subtree_com[base], pin.centerOfMass(pm, pd, q)) < RELATIVE_TOLERANCE
    )

    mass_mj = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass_mj)
    mass_pin = pin.crba(pm, pd, q)
    mass_pin = np.triu(mass_pin) + np.triu(mass_pin, 1).T
    assert rel_err(smap.pin_matrix_from_mj(mass_mj, q), mass_pin) < RELATIVE_TOLERANCE

    nle_pin = pin.nonLinearEffects(pm, pd, q, v)
    assert (
        rel_err(smap.pin_bias_from_mj(d.qfrc_bias, mass_mj, q, v), nle_pin)
        < RELATIVE_TOLERANCE
    )

    pin.computeJointJacobians(pm, pd, q)
    pin.updateFramePlacements(pm, pd)
    rot_base = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    for name in END_EFFECTORS:
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        # qvel_mj = T v_pin with T = blockdiag(R_base, I, I): J_pin = J_mj[:, perm] T.
        jac_mj = np.vstack([jacp, jacr])[:, smap.pin_from_mj_dof]
        jac_mj[:, :3] = jac_mj[:, :3] @ rot_base
        fid = pm.getFrameId(name)
        jac_pin = pin.getFrameJacobian(
            pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        assert rel_err(jac_mj, jac_pin) < RELATIVE_TOLERANCE, name
        assert (
            rel_err(d.site_xpos[site], pd.oMf[fid].translation) < RELATIVE_TOLERANCE
        ), name


def test_model_structure(models: RobotModels) -> None:
    """Free base, a torque motor per actuated joint with the URDF effort, 1 ms step."""
    m = models.mj_model
    assert m.opt.timestep == pytest.approx(1e-3)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert m.nu == len(hinges) == models.pin_model.nv - 6
    pm = models.pin_model
    for a in range(m.nu):
        joint = m.joint(m.actuator_trnid[a, 0]).name
        effort = pm.effortLimit[pm.idx_vs[pm.getJointId(joint)]]
        assert m.actuator_ctrlrange[a, 1] == pytest.approx(effort), joint
        assert m.actuator_gainprm[a, 0] == 1.0 and m.actuator_biastype[a] == 0
    sensors = {m.sensor(i).name for i in range(m.nsensor)}
    feet = models.config.end_effector_names("foot")
    assert len(feet) == 2
    assert {
        f"{foot}_{kind}" for foot in feet for kind in ("force", "torque")
    } <= sensors


def test_robot_never_collides_with_itself(models: RobotModels) -> None:
    """Robot-robot geom pairs are filtered by the collision bits; robot-floor not."""
    m = models.mj_model
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    robot = [
        g
        for g in range(m.ngeom)
        if m.geom_bodyid[g] != 0 and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]
    assert len(robot) > 20

    def collide(a: int, b: int) -> bool:
        return bool(
            m.geom_contype[a] & m.geom_conaffinity[b]
            or m.geom_contype[b] & m.geom_conaffinity[a]
        )

    assert not any(collide(a, b) for a in robot for b in robot)
    assert all(collide(a, floor) for a in robot)


def test_variant_changes_only_named_limits(models: RobotModels) -> None:
    from server.robot.model_loading import load_models

    strong = load_models("talos_strong_arms")
    stock = models.pin_model.effortLimit
    raised = strong.pin_model.effortLimit
    overrides = models.config.variant("talos_strong_arms").effort_overrides
    pm = models.pin_model
    for j in range(2, pm.njoints):
        name = pm.names[j]
        idx = pm.idx_vs[j]
        expected = overrides.get(name, stock[idx])
        assert raised[idx] == pytest.approx(expected), name


def test_gravity_is_the_scenes_in_both_models(models: RobotModels) -> None:
    """The scene sets gravity; Pinocchio's model takes it; the controller reads it."""
    from server.robot.dynamics import RobotDynamics

    assert np.array_equal(models.mj_model.opt.gravity, [0.0, 0.0, -9.81])
    assert np.array_equal(models.pin_model.gravity.linear, models.mj_model.opt.gravity)
    assert models.gravity_acceleration == 9.81
    dyn = RobotDynamics(models.pin_model, END_EFFECTORS)
    assert dyn.gravity_acceleration == models.gravity_acceleration


def test_models_with_different_gravity_are_refused(models: RobotModels) -> None:
    from dataclasses import replace

    from server.core.errors import ModelError

    other = pin.Model(models.pin_model)
    other.gravity.linear = np.array([0.0, 0.0, -1.62])
    with pytest.raises(ModelError, match="gravity"):
        replace(models, pin_model=other)
    other.gravity.linear = np.array([0.5, 0.0, -9.81])
    with pytest.raises(ModelError, match="along −z"):
        from server.robot.dynamics import RobotDynamics

        RobotDynamics(other, END_EFFECTORS)
