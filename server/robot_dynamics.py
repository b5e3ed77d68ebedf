"""The controller's view of the robot dynamics (paper §II-A, eq. 1–3), via Pinocchio.

One :meth:`RobotDynamics.update` per control tick computes what the balancing
controller reads — the CoM, its velocity and Jacobian, and the pose, Jacobian and
twist of every end-effector frame — and nothing more (eq. 7 needs no mass matrix).
Gravity torques, M and the nonlinear effects are computed on request.

Frames: end-effector Jacobians are ``LOCAL_WORLD_ALIGNED`` — the twist of the frame
origin with axes parallel to the world — so a wrench (force, moment at the frame
origin) expressed in world axes maps to generalized forces by Jᵀ.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from server.errors import ModelError

FloatArray = npt.NDArray[np.float64]


class RobotDynamics:
    """Pinocchio model + data for one robot, updated once per tick."""

    def __init__(self, model: pin.Model, end_effectors: tuple[str, ...]) -> None:
        self.model = model
        self.data = model.createData()
        self.nv = model.nv
        self.n_joints = model.nv - 6
        self.mass = float(pin.computeTotalMass(model))
        """Total mass m [kg]."""
        missing = [name for name in end_effectors if not model.existFrame(name)]
        if missing:
            raise ModelError(f"Frames {missing} not in the Pinocchio model")
        self.end_effectors = end_effectors
        self._frame_ids = {name: model.getFrameId(name) for name in end_effectors}
        self._jacobians = {name: np.zeros((6, self.nv)) for name in end_effectors}
        self._com_velocity = np.zeros(3)
        self.q = pin.neutral(model)
        self.v = np.zeros(self.nv)
        self.gravity = np.zeros(self.nv)
        """Generalized gravity forces g(q) (nv,) [N, N·m], after compute_gravity()."""

    def update(self, q: FloatArray, v: FloatArray) -> None:
        """Kinematics, Jacobians and CoM at (q (nq,), v (nv,)), Pinocchio convention."""
        self.q[:] = q
        self.v[:] = v
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)  # forward kinematics + joint J
        pin.updateFramePlacements(model, data)
        pin.jacobianCenterOfMass(model, data, q, False)  # com[0], Jcom
        np.dot(data.Jcom, v, out=self._com_velocity)
        for name, fid in self._frame_ids.items():
            self._jacobians[name][:] = pin.getFrameJacobian(
                self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )

    def compute_gravity(self) -> FloatArray:
        """g(q) (nv,) at the last update's configuration."""
        self.gravity[:] = pin.computeGeneralizedGravity(self.model, self.data, self.q)
        return self.gravity

    def mass_matrix(self) -> FloatArray:
        """M(q) (nv, nv), symmetric, at the last update's configuration."""
        m = pin.crba(self.model, self.data, self.q)
        return np.triu(m) + np.triu(m, 1).T

    # --- read-only accessors (valid after update) -----------------------------
    @property
    def com(self) -> FloatArray:
        """CoM position x_c in the world (3,) [m]."""
        return self.data.com[0]

    @property
    def com_velocity(self) -> FloatArray:
        """CoM velocity (3,) [m/s] = J_com v."""
        return self._com_velocity

    @property
    def com_jacobian(self) -> FloatArray:
        """J_com (3, nv): ẋ_c = J_com v."""
        return self.data.Jcom

    def frame_position(self, name: str) -> FloatArray:
        """World position of an end-effector frame (3,) [m]."""
        return self.data.oMf[self._frame_ids[name]].translation

    def frame_rotation(self, name: str) -> FloatArray:
        """World-from-frame rotation of an end-effector frame (3, 3)."""
        return self.data.oMf[self._frame_ids[name]].rotation

    def frame_jacobian(self, name: str) -> FloatArray:
        """LOCAL_WORLD_ALIGNED Jacobian of an end-effector frame (6, nv)."""
        return self._jacobians[name]

    def joint_jacobian_com_coordinates(
        self, name: str, out: FloatArray | None = None
    ) -> FloatArray:
        """J̄ (6, n): the frame's twist per joint velocity at fixed CoM-frame twist.

        In CoM coordinates (v_c = (ẋ_c, ω_hip), q̇) a frame moves as
        ``v = Ad v_c + J̄ q̇`` (paper eq. 2, J = [Ad  J̄]). Holding v_c fixed, the
        robot's rigid motion is fixed, so J̄ = J_q − [J_com,q; 0]: only the linear
        rows change, by the CoM's own joint Jacobian. Used by eq. (7).
        """
        jbar = np.array(self._jacobians[name][:, 6:]) if out is None else out
        if out is not None:
            jbar[:] = self._jacobians[name][:, 6:]
        jbar[:3] -= self.data.Jcom[:, 6:]
        return jbar

    def frame_velocity(self, name: str) -> FloatArray:
        """Twist (linear, angular) of the frame origin in world axes (6,)."""
        return self._jacobians[name] @ self.v

    def base_rotation(self) -> FloatArray:
        """World-from-base rotation (3, 3) from the free-flyer quaternion."""
        return pin.Quaternion(
            self.q[6], self.q[3], self.q[4], self.q[5]
        ).toRotationMatrix()
