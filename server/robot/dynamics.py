"""The controller's view of the robot dynamics (paper §II-A, eq. 1–3), via Pinocchio.

One :meth:`RobotDynamics.update` per control tick computes what the balancing
controller reads — the CoM, its velocity and Jacobian, and the pose, Jacobian and
twist of every end-effector frame — and nothing more (eq. 7 needs no mass matrix,
no gravity torques and no nonlinear effects).

Frames: end-effector Jacobians are ``LOCAL_WORLD_ALIGNED`` — the twist of the frame
origin with axes parallel to the world — so a wrench (force, moment at the frame
origin) expressed in world axes maps to generalized forces by Jᵀ.

Speed (the tick runs at 1 kHz): the frame Jacobians and J_com sit in one stacked
array, so one matrix-vector product gives every frame twist and the CoM velocity;
the CoM, the end-effector poses and the base rotation are read through numpy views
of Pinocchio's data taken once (an attribute access through ``data`` costs
0.3–1.3 µs); J̄ of eq. (7) is formed only when asked for (the torque map uses it
every few ticks). Only the end-effector frames' placements are updated
(``getFrameJacobian`` writes them): ``data.oMf`` of other frames is not maintained.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from server.core.errors import ModelError
from server.core.types import FloatArray

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def vertical_gravity(gravity: FloatArray) -> float:
    """g [m/s²] of a gravity vector (3,) that must be (0, 0, −g) with g > 0.

    The controller and the stability analyses take the world's z axis as up.
    """
    gx, gy, gz = (float(x) for x in gravity)
    if gx != 0.0 or gy != 0.0 or not gz < 0.0:
        raise ModelError(
            f"gravity must point along −z (z up), got ({gx}, {gy}, {gz}) m/s²"
        )
    return -gz


class RobotDynamics:
    """Pinocchio model + data for one robot, updated once per tick."""

    def __init__(self, model: pin.Model, end_effectors: tuple[str, ...]) -> None:
        self.model = model
        self.data = model.createData()
        self.nv = model.nv
        self.n_joints = model.nv - 6
        self.mass = float(pin.computeTotalMass(model))
        """Total mass m [kg]."""
        self.gravity_acceleration = vertical_gravity(model.gravity.linear)
        """g [m/s²] of the model: gravity is (0, 0, −g) in the world."""
        missing = [name for name in end_effectors if not model.existFrame(name)]
        if missing:
            raise ModelError(f"Frames {missing} not in the Pinocchio model")
        if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError("Joint 1 of the Pinocchio model must be the free flyer")
        self.end_effectors = end_effectors
        self._frame_ids = {name: model.getFrameId(name) for name in end_effectors}
        self._fids = tuple(self._frame_ids.values())
        self.index = {name: k for k, name in enumerate(end_effectors)}
        """End-effector name -> its block k in the stacked per-frame arrays."""
        k = len(end_effectors)
        self.jacobians = np.zeros((6 * k + 3, self.nv))
        """Stacked LOCAL_WORLD_ALIGNED frame Jacobians, then J_com (6k + 3, nv)."""
        self._j_all = self.jacobians[: 6 * k].reshape(k, 6, self.nv)
        self._jcom_copy = self.jacobians[6 * k :]
        self._jbar_all = np.zeros((k, 6, self.n_joints))
        """Stacked J̄ of eq. (7) (k, 6, n), see joint_jacobian_com_coordinates."""
        self._jbar_stale = True
        self._velocities = np.zeros(6 * k + 3)
        self.twists = self._velocities[: 6 * k].reshape(k, 6)
        """Frame twists (linear, angular) in world axes (k, 6) [m/s, rad/s]."""
        self._com_velocity = self._velocities[6 * k :]
        # views of Pinocchio's data, valid for the data's lifetime (fixed storage)
        data = self.data
        self._com = data.com[0]
        self._jcom = data.Jcom
        self._base_rotation = data.oMi[1].rotation
        self._frame_translation = {
            name: data.oMf[fid].translation for name, fid in self._frame_ids.items()
        }
        self._frame_rotation = {
            name: data.oMf[fid].rotation for name, fid in self._frame_ids.items()
        }
        self.q = pin.neutral(model)
        self.v = np.zeros(self.nv)

    def update(self, q: FloatArray, v: FloatArray) -> None:
        """Kinematics, Jacobians, twists and CoM at (q (nq,), v (nv,)).

        Pinocchio convention. Twists and CoM velocity: one product with the stacked
        Jacobians, whatever the number of frames.
        """
        self.q[:] = q
        self.v[:] = v
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)  # forward kinematics + joint J
        pin.jacobianCenterOfMass(model, data, False)  # com[0], Jcom (kinematics done)
        j_all = self._j_all
        for k, fid in enumerate(self._fids):  # also places the frame (data.oMf)
            j_all[k] = pin.getFrameJacobian(model, data, fid, _LWA)
        self._jcom_copy[:] = self._jcom
        np.dot(self.jacobians, v, out=self._velocities)
        self._jbar_stale = True

    # --- read-only accessors (valid after update) -----------------------------
    @property
    def com(self) -> FloatArray:
        """CoM position x_c in the world (3,) [m] (a view, updated in place)."""
        return self._com

    @property
    def com_velocity(self) -> FloatArray:
        """CoM velocity (3,) [m/s] = J_com v."""
        return self._com_velocity

    @property
    def com_jacobian(self) -> FloatArray:
        """J_com (3, nv): ẋ_c = J_com v."""
        return self._jcom

    def frame_position(self, name: str) -> FloatArray:
        """World position of an end-effector frame (3,) [m] (a view)."""
        return self._frame_translation[name]

    def frame_rotation(self, name: str) -> FloatArray:
        """World-from-frame rotation of an end-effector frame (3, 3) (a view)."""
        return self._frame_rotation[name]

    def frame_jacobian(self, name: str) -> FloatArray:
        """LOCAL_WORLD_ALIGNED Jacobian of an end-effector frame (6, nv)."""
        return self._j_all[self.index[name]]

    def joint_jacobian_com_coordinates(
        self, name: str, out: FloatArray | None = None
    ) -> FloatArray:
        """J̄ (6, n): the frame's twist per joint velocity at fixed CoM-frame twist.

        In CoM coordinates (v_c = (ẋ_c, ω_hip), q̇) a frame moves as
        ``v = Ad v_c + J̄ q̇`` (paper eq. 2, J = [Ad  J̄]). Holding v_c fixed, the
        robot's rigid motion is fixed, so J̄ = J_q − [J_com,q; 0]: only the linear
        rows change, by the CoM's own joint Jacobian. Used by eq. (7).
        """
        jbar = self._jbar()[self.index[name]]
        if out is None:
            return jbar.copy()
        out[:] = jbar
        return out

    @property
    def jbar_stacked(self) -> FloatArray:
        """J̄ of every end-effector, stacked (6k, n) in ``end_effectors`` order."""
        return self._jbar().reshape(-1, self.n_joints)

    def _jbar(self) -> FloatArray:
        """(k, 6, n) J̄ of the last update, formed on the first request after it."""
        if self._jbar_stale:
            jbar = self._jbar_all
            np.subtract(self._j_all[:, :3, 6:], self._jcom[:, 6:], out=jbar[:, :3])
            jbar[:, 3:] = self._j_all[:, 3:, 6:]
            self._jbar_stale = False
        return self._jbar_all

    def base_rotation(self) -> FloatArray:
        """World-from-base rotation (3, 3), from the free-flyer joint's placement.

        Forward kinematics already turned the quaternion into this matrix (a view).
        """
        return self._base_rotation
