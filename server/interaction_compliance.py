"""Cartesian compliances on the interaction end-effectors (paper §II-B, ref. [5]).

Each interaction end-effector (a hand, a free foot) is held towards its desired pose
by a spring-damper: the commanded wrench, at the frame origin in world axes, is
``F_cmd = K (x_d − x) − D ẋ`` with the rotation error ``log(R_d Rᵀ)``. The robot
expects the environment to answer with the opposite wrench, so the interaction
wrench ON the robot used in eq. (5) and (9) is ``F_int = −F_cmd`` — commanded, not
measured, as in the paper.

Per tick, for k end-effectors: one pose read and one ``log3`` each, then a handful
of numpy calls on (k, 6) arrays and the total at the CoM in plain floats.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from server.controller_config import BalanceGains, EndEffector
from server.robot_dynamics import RobotDynamics

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
Wrench6 = tuple[float, float, float, float, float, float]


class InteractionCompliances:
    """F_int of up to ``capacity`` interaction end-effectors, in preallocated arrays."""

    def __init__(self, capacity: int) -> None:
        self.wrenches = np.zeros((capacity, 6))
        """F_int on the robot (k, 6) [N, N·m] of the last :meth:`compute`, rows in the
        order of its ``names``; force at the frame origin, world axes."""
        self._position = np.zeros((capacity, 3))
        self._error = np.zeros((capacity, 6))
        self._damping = np.zeros((capacity, 6))
        self._stiffness = np.zeros((capacity, 6))
        self._gains: BalanceGains | None = None

    def compute(
        self,
        dyn: RobotDynamics,
        end_effectors: Mapping[str, EndEffector],
        names: Sequence[str],
        rows: IntArray,
        gains: BalanceGains,
        com: tuple[float, float, float],
    ) -> Wrench6:
        """F_int of ``names`` (``rows``: their indices in ``dyn.twists``) and their
        total (force, moment at the CoM ``com`` [m]) in world axes [N, N·m]."""
        k = len(names)
        f_int = self.wrenches[:k]
        if not k:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if gains is not self._gains:
            self._damping[:, :3] = gains.hand_damping
            self._damping[:, 3:] = gains.hand_rot_damping
            self._stiffness[:, :3] = gains.hand_stiffness
            self._stiffness[:, 3:] = gains.hand_rot_stiffness
            self._gains = gains
        position = self._position[:k]
        error = self._error[:k]
        for j, name in enumerate(names):
            ee = end_effectors[name]
            pose = dyn.frame_pose(name)
            position[j] = pose[:3, 3]
            error[j, :3] = ee.target_position
            error[j, 3:] = pin.log3(ee.target_rotation @ pose[:3, :3].T)
        # F_int = −F_cmd = D ẋ − K (x_d − x)
        np.multiply(dyn.twists[rows], self._damping[:k], out=f_int)
        error[:, :3] -= position
        error *= self._stiffness[:k]
        f_int -= error
        cx, cy, cz = com
        sfx = sfy = sfz = smx = smy = smz = 0.0
        for (px, py, pz), (fx, fy, fz, mx, my, mz) in zip(
            position.tolist(), f_int.tolist(), strict=True
        ):
            rx, ry, rz = px - cx, py - cy, pz - cz
            sfx += fx
            sfy += fy
            sfz += fz
            smx += mx + ry * fz - rz * fy
            smy += my + rz * fx - rx * fz
            smz += mz + rx * fy - ry * fx
        return (sfx, sfy, sfz, smx, smy, smz)
