"""The CoM-coordinate Jacobians of eq. (2) and (7), against Pinocchio's full Jacobians.

Oracle: build a generalized velocity v (Pinocchio base coordinates) whose CoM
velocity and hip angular velocity vanish while the joints move with q̇; the frame
twist J v must then equal J̄ q̇. And with joints frozen, the frame must move
rigidly with the CoM frame: twist = Ad(p − x_c) v_c.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from server.robot.config import load_robot_config
from server.robot.dynamics import RobotDynamics
from server.robot.model_loading import RobotModels, start_configuration

TOLERANCE = 1e-10  # linear algebra on O(1) numbers: round-off only
FRAMES = load_robot_config().end_effector_names()


@pytest.fixture(scope="module")
def dyn(models: RobotModels) -> RobotDynamics:
    return RobotDynamics(models.pin_model, FRAMES)


@pytest.mark.parametrize("seed", range(5))
def test_jbar_is_the_joint_jacobian_at_fixed_com_frame(dyn, models, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = start_configuration(models.config, models.pin_model)
    q[7:] += rng.uniform(-0.3, 0.3, dyn.n_joints)
    quat = pin.Quaternion(pin.utils.rpyToMatrix(*rng.uniform(-0.3, 0.3, 3)))
    q[3:7] = quat.coeffs()
    dyn.update(q, np.zeros(dyn.nv))
    qdot = rng.normal(size=dyn.n_joints)
    jcom = dyn.com_jacobian
    # base angular velocity 0; base linear velocity cancels the CoM motion.
    v = np.zeros(dyn.nv)
    v[6:] = qdot
    v[:3] = np.linalg.solve(jcom[:, :3], -jcom[:, 6:] @ qdot)
    assert np.abs(jcom @ v).max() < TOLERANCE
    for name in FRAMES:
        twist = dyn.frame_jacobian(name) @ v
        jbar = dyn.joint_jacobian_com_coordinates(name)
        assert np.abs(twist - jbar @ qdot).max() < TOLERANCE, name


def test_frozen_joints_move_rigidly_with_the_com_frame(dyn, models) -> None:
    rng = np.random.default_rng(11)
    q = start_configuration(models.config, models.pin_model)
    dyn.update(q, np.zeros(dyn.nv))
    v = np.zeros(dyn.nv)
    v[:6] = rng.normal(size=6)
    com_vel = dyn.com_jacobian @ v
    omega = dyn.base_rotation() @ v[3:6]
    for name in FRAMES:
        r = dyn.frame_position(name) - dyn.com
        expected = np.concatenate([com_vel + np.cross(omega, r), omega])
        assert np.abs(dyn.frame_jacobian(name) @ v - expected).max() < TOLERANCE, name
