"""Map states between MuJoCo and Pinocchio — the only place that does.

Differences handled (docs/design-notes.md, "State conventions"):

* joint order: Pinocchio orders the URDF tree depth-first (legs first), MuJoCo keeps
  the URDF order; both are matched by joint name, once, into index tables;
* quaternions: MuJoCo (and viser) are w-x-y-z, Pinocchio's free-flyer is x-y-z-w;
* base velocity: MuJoCo's free-joint linear velocity is in the world frame and its
  angular velocity in the base frame; Pinocchio's free-flyer twist is entirely in
  the base frame.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from server.core.errors import ModelError
from server.core.types import FloatArray
from server.robot.model_loading import ROOT_JOINT


def quat_wxyz_to_xyzw(quat_wxyz: FloatArray) -> FloatArray:
    """(4,) w-x-y-z (MuJoCo, viser) -> (4,) x-y-z-w (Pinocchio)."""
    return np.array([quat_wxyz[1], quat_wxyz[2], quat_wxyz[3], quat_wxyz[0]])


def quat_xyzw_to_wxyz(quat_xyzw: FloatArray) -> FloatArray:
    """(4,) x-y-z-w (Pinocchio) -> (4,) w-x-y-z (MuJoCo, viser)."""
    return np.array([quat_xyzw[3], quat_xyzw[0], quat_xyzw[1], quat_xyzw[2]])


def rotation_to_quat_wxyz(rotation: FloatArray) -> FloatArray:
    """(3, 3) rotation matrix -> (4,) unit quaternion w-x-y-z."""
    quat_wxyz = np.empty(4)
    mujoco.mju_mat2Quat(quat_wxyz, np.ascontiguousarray(rotation, dtype=float).ravel())
    return quat_wxyz


class StateMap:
    """Index tables between a MuJoCo model and a Pinocchio model of the same robot.

    Pinocchio's configuration is ``q = (p_base (3), quat_xyzw (4), q_joints (n))`` and
    its velocity ``v = (v_base_local (3), w_base_local (3), dq_joints (n))``.
    """

    def __init__(self, mj_model: mujoco.MjModel, pin_model: pin.Model) -> None:
        root = mj_model.joint(ROOT_JOINT)
        if root.type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise ModelError(f"MuJoCo joint '{ROOT_JOINT}' is not a free joint")
        self.root_qadr = int(root.qposadr[0])
        self.root_dofadr = int(root.dofadr[0])
        self.joint_names: tuple[str, ...] = tuple(pin_model.names[2:])
        """Actuated joint names in Pinocchio order (universe and root skipped)."""
        qadr, dofadr, act = [], [], []
        actuator_of_joint = {
            int(mj_model.actuator_trnid[a, 0]): a for a in range(mj_model.nu)
        }
        for name in self.joint_names:
            jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ModelError(f"Joint '{name}' of Pinocchio missing in MuJoCo")
            qadr.append(int(mj_model.jnt_qposadr[jid]))
            dofadr.append(int(mj_model.jnt_dofadr[jid]))
            if jid not in actuator_of_joint:
                raise ModelError(f"Joint '{name}' has no MuJoCo actuator")
            act.append(actuator_of_joint[jid])
        self.mj_qadr = np.array(qadr)
        """(n,) MuJoCo qpos index of each Pinocchio joint."""
        self.mj_dofadr = np.array(dofadr)
        """(n,) MuJoCo qvel index of each Pinocchio joint."""
        self.mj_actuator = np.array(act)
        """(n,) MuJoCo actuator driving each Pinocchio joint."""
        self.nq, self.nv = pin_model.nq, pin_model.nv
        r = self.root_qadr
        self._q_take = np.concatenate(
            [np.arange(r, r + 3), np.arange(r + 4, r + 7), [r + 3], self.mj_qadr]
        )
        """(nq,) MuJoCo qpos index of each Pinocchio q entry (x-y-z-w quaternion)."""
        d = self.root_dofadr
        self._v_take = np.concatenate([np.arange(d + 3, d + 6), self.mj_dofadr])
        """(nv − 3,) MuJoCo qvel index of Pinocchio v[3:] (angular base, joints)."""
        self.n_joints = len(self.joint_names)
        # Pinocchio dof index of each MuJoCo dof (for matrices).
        perm = np.empty(self.nv, dtype=int)
        perm[:6] = np.arange(self.root_dofadr, self.root_dofadr + 6)
        perm[6:] = self.mj_dofadr
        self.pin_from_mj_dof = perm
        """(nv,) for Pinocchio dof i, the MuJoCo dof index (root first)."""

    # --- configurations -------------------------------------------------------
    def q_pin(self, qpos: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """MuJoCo qpos -> Pinocchio q (nq,)."""
        q = np.empty(self.nq) if out is None else out
        q[:] = qpos[self._q_take]  # one gather (faster than np.take with out)
        return q

    def v_pin(
        self, qpos: FloatArray, qvel: FloatArray, out: FloatArray | None = None
    ) -> FloatArray:
        """MuJoCo (qpos, qvel) -> Pinocchio v (nv,), base twist in the base frame."""
        v = np.empty(self.nv) if out is None else out
        r, d = self.root_qadr, self.root_dofadr
        # Rᵀ v_world in floats, R as mju_quat2Mat forms it (numpy and MuJoCo calls
        # on 3-vectors cost more than the arithmetic)
        w, x, y, z = qpos[r + 3 : r + 7].tolist()
        a, b, c = qvel[d : d + 3].tolist()
        q00, q01, q02, q03 = w * w, w * x, w * y, w * z
        q11, q12, q13 = x * x, x * y, x * z
        q22, q23, q33 = y * y, y * z, z * z
        v[0:3] = (
            (q00 + q11 - q22 - q33) * a + 2 * (q12 + q03) * b + 2 * (q13 - q02) * c,
            2 * (q12 - q03) * a + (q00 - q11 + q22 - q33) * b + 2 * (q23 + q01) * c,
            2 * (q13 + q02) * a + 2 * (q23 - q01) * b + (q00 - q11 - q22 + q33) * c,
        )
        v[3:] = qvel[self._v_take]
        return v

    def write_mj(
        self, q: FloatArray, v: FloatArray | None, qpos: FloatArray, qvel: FloatArray
    ) -> None:
        """Pinocchio (q, v) -> MuJoCo qpos, qvel (written in place)."""
        r, d = self.root_qadr, self.root_dofadr
        qpos[r : r + 3] = q[0:3]
        qpos[r + 3] = q[6]
        qpos[r + 4 : r + 7] = q[3:6]
        qpos[self.mj_qadr] = q[7:]
        if v is None:
            qvel[:] = 0.0
            return
        rot = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        qvel[d : d + 3] = rot @ v[0:3]
        qvel[d + 3 : d + 6] = v[3:6]
        qvel[self.mj_dofadr] = v[6:]

    def ctrl_from_tau(self, tau: FloatArray, ctrl: FloatArray) -> None:
        """Joint torques (n,) in Pinocchio order -> MuJoCo ctrl (nu,), in place."""
        ctrl[self.mj_actuator] = tau

    def pin_matrix_from_mj(self, mat_mj: FloatArray, q: FloatArray) -> FloatArray:
        """A (nv, nv) MuJoCo-dof matrix (e.g. M) in Pinocchio dof order and frames.

        The base block of MuJoCo uses the world-frame linear velocity; with
        T = blockdiag(R, I, I) mapping v_pin to qvel_mj, M_pin = Tᵀ M_mj T.
        """
        perm = self.pin_from_mj_dof
        m = mat_mj[np.ix_(perm, perm)]
        t = np.eye(self.nv)
        t[:3, :3] = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        return t.T @ m @ t

    def pin_vector_from_mj(self, vec_mj: FloatArray, q: FloatArray) -> FloatArray:
        """A (nv,) MuJoCo generalized force (e.g. qfrc_applied) in Pinocchio order.

        Returns Tᵀ f with T = blockdiag(R, I, I) (power-consistent: fᵀ qvel = f_pinᵀ v).
        """
        f = vec_mj[self.pin_from_mj_dof].copy()
        rot = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        f[:3] = rot.T @ f[:3]
        return f

    def pin_bias_from_mj(
        self,
        qfrc_bias: FloatArray,
        mass_matrix_mj: FloatArray,
        q: FloatArray,
        v: FloatArray,
    ) -> FloatArray:
        """MuJoCo's bias forces as Pinocchio's nonlinear effects (nv,).

        With qvel = T v, the accelerations differ by Ṫ v = (R (ω × v_lin), 0, 0), so
        nle_pin = Tᵀ (qfrc_bias + M_mj Ṫ v).
        """
        rot = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        tdot_v = np.zeros(self.nv)
        d = self.root_dofadr
        tdot_v[d : d + 3] = rot @ np.cross(v[3:6], v[0:3])
        return self.pin_vector_from_mj(qfrc_bias + mass_matrix_mj @ tdot_v, q)
