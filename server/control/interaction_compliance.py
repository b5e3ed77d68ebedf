"""Cartesian compliances on the interaction end-effectors (paper §II-B, ref. [5]).

Each interaction end-effector (a hand, a free foot) is held towards its desired pose
by a spring-damper: the commanded wrench, at the frame origin in world axes, is
``F_cmd = K (x_d − x) − D ẋ`` with the rotation error ``log(R_d Rᵀ)``. The robot
expects the environment to answer with the opposite wrench, so the interaction
wrench ON the robot used in eq. (5) and (9) is ``F_int = −F_cmd`` — commanded, not
measured, as in the paper.

Per tick, for each of the k (at most a few) end-effectors: one 3 × 3 product and one
``log3``, the rest in plain floats (numpy calls on 3- and 6-vectors cost more than
the arithmetic), one row written into the wrench array; the total at the CoM in
plain floats.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from server.control.config import BalanceGains, EndEffector
from server.robot.dynamics import RobotDynamics

Wrench6 = tuple[float, float, float, float, float, float]


class InteractionCompliances:
    """F_int of up to ``capacity`` interaction end-effectors, in preallocated arrays."""

    def __init__(self, capacity: int) -> None:
        self.wrenches = np.zeros((capacity, 6))
        """F_int on the robot (k, 6) [N, N·m] of the last :meth:`compute`, rows in the
        order of its ``names``; force at the frame origin, world axes."""
        self._rot_error = np.zeros((3, 3))
        self._gain_floats = (0.0, 0.0, 0.0, 0.0)
        """(K, D, K_rot, D_rot) of ``_gains``."""
        self._gains: BalanceGains | None = None

    def compute(
        self,
        dyn: RobotDynamics,
        end_effectors: Mapping[str, EndEffector],
        names: Sequence[str],
        rows: Sequence[int],
        gains: BalanceGains,
        com: tuple[float, float, float],
    ) -> Wrench6:
        """F_int of ``names`` (``rows``: their indices in ``dyn.twists``) and their
        total (force, moment at the CoM ``com`` [m]) in world axes [N, N·m]."""
        k = len(names)
        if not k:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if gains is not self._gains:
            self._gain_floats = (
                gains.hand_stiffness,
                gains.hand_damping,
                gains.hand_rot_stiffness,
                gains.hand_rot_damping,
            )
            self._gains = gains
        kp, kd, kr, dr = self._gain_floats
        rot_error = self._rot_error
        twists = dyn.twists
        wrenches = self.wrenches
        cx, cy, cz = com
        sfx = sfy = sfz = smx = smy = smz = 0.0
        for j, name in enumerate(names):
            ee = end_effectors[name]
            px, py, pz = dyn.frame_position(name).tolist()
            tx, ty, tz = ee.target_position.tolist()
            np.dot(ee.target_rotation, dyn.frame_rotation(name).T, out=rot_error)
            ex, ey, ez = pin.log3(rot_error).tolist()
            vx, vy, vz, wx, wy, wz = twists[rows[j]].tolist()
            # F_int = −F_cmd = D ẋ − K (x_d − x)
            fx = kd * vx - kp * (tx - px)
            fy = kd * vy - kp * (ty - py)
            fz = kd * vz - kp * (tz - pz)
            mx = dr * wx - kr * ex
            my = dr * wy - kr * ey
            mz = dr * wz - kr * ez
            wrenches[j] = (fx, fy, fz, mx, my, mz)
            # the total at the CoM: move_moment_point written out in floats
            # (0.3 µs per end-effector; the call costs 2 µs)
            rx, ry, rz = px - cx, py - cy, pz - cz
            sfx += fx
            sfy += fy
            sfz += fz
            smx += mx + ry * fz - rz * fy
            smy += my + rz * fx - rx * fz
            smz += mz + rx * fy - ry * fx
        return (sfx, sfy, sfz, smx, smy, smz)
