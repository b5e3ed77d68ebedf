"""Cartesian compliances on the interaction end-effectors (paper §II-B, ref. [5]).

Each interaction end-effector (a hand, a free foot) is held towards its desired pose
by a spring-damper: the commanded wrench, at the frame origin in world axes, is
``F_cmd = K (x_d − x) − D ẋ`` with the rotation error ``log(R_d Rᵀ)``. The robot
expects the environment to answer with the opposite wrench: the paper's interaction
wrench ON the robot in eq. (5) and (9) is ``F_int = −F_cmd``, commanded, not measured.

That holds while the limb can exert F_cmd. When its joints saturate (a hand pulled
harder than its elbow can resist), the environment's real wrench is larger and the
commanded one keeps growing with the spring's stretch; balancing on it tips the
robot over. Two gains (``measured_interaction`` β, default 1, and
``arm_yield_force``, default 100 N; both 0 is the paper's controller, which falls
under −100 N on one hand — README "Balance that lasts") handle that case; a limb
within its limits never gives way, so until one does the law is the paper's:

* while a limb gives way (below) and touches nothing, the balancing law uses
  ``(1 − β)(−F_cmd) + β F_meas``, F_meas its F/T reading (the wrench of the
  environment on the hand or foot, at its frame, world axes), low-pass filtered
  with :data:`SENSOR_TIME_CONSTANT`. A force on a free limb is a push (a student's,
  a drag, a carried load) that does not depend on what the robot does. An
  end-effector touching a surface keeps the paper's −F_cmd: the surface's answer
  follows the robot's own motion, and balancing on it closes a loop through the
  surface (measured with β = 1 on table_push: the hands' reaction grows as the
  CoM leans forward for it, and TALOS falls at 1.9 s). A limb that holds keeps
  −F_cmd as well: counting a step load in full at once (measured) makes the QP
  ask the feet for it before the CoM has moved, and the feet are yanked round
  (−80 N at once on one hand: 12–95° instead of 4°). The share moves between the
  two over 0.2 s (:data:`SHARE_RATE`);
* a limb gives way when its joints sit at their effort limits, it touches
  nothing and its spring is stretched beyond ``arm_yield_force`` / K (the hand
  pulled further than any force the limb has could bring it back). Then, while
  it stays saturated, the spring's target slides towards the end-effector
  (``offset``): the limb goes limp instead of dragging the robot after a load it
  cannot hold; once it is no longer saturated the offset slides back, ten times
  slower.

Eq. (7) keeps ``−F_cmd`` (of the yielded spring): feeding the measured wrench
forward in the torques would, against a rigid surface, push back on the limb's
own push (a loop gain of one).

Per tick, for each of the k (at most a few) end-effectors: one 3 × 3 product and one
``log3``, the rest in plain floats (numpy calls on 3- and 6-vectors cost more than
the arithmetic), one row written into the wrench array; the total at the CoM in
plain floats.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from server.control.config import BalanceGains, EndEffector
from server.robot.dynamics import RobotDynamics

Wrench6 = tuple[float, float, float, float, float, float]
Sensor = Callable[[str, np.ndarray], None]
"""Writes an end-effector's measured external wrench (6,) into the given array."""

SENSOR_TIME_CONSTANT = 0.02
"""[s] of the first-order filter on F/T readings (8 Hz: impacts and the limb's
own inertial forces are smoothed, a push is followed within a few ticks)."""
YIELD_END = 0.001
"""[m] A returning target this close to its own is back: the yield ends."""
RETURN_SHARE = 0.1
"""An offset slides back at this share of YIELD_RATE once the limb is free."""
YIELD_RATE = 12.0
"""[1/s] How fast a yielding target takes up the spring's excess stretch (measured
on −100 N applied at once to a hand: 1–4 /s let the arm drag the robot over)."""
SHARE_RATE = 5.0
"""[1/s] How fast an end-effector's share of measured wrench moves between 0 and
β: 0.2 s from the paper's law to the measured one. (−100 N on one hand: with 1 s
it holds applied at once and falls ramped over 10 s, with 0.2 s the reverse; see
the README's "Balance that lasts".)"""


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
        self.sensor: Sensor | None = None
        """The F/T readings (set by the simulation; None: no sensors, β ignored)."""
        self.dt = 0.001
        """Control period [s] (the filter's and the yield's time step)."""
        self.law_wrenches = np.zeros((capacity, 6))
        """The F_int each end-effector contributed to the law (rows as wrenches)."""
        self.filtered: dict[str, np.ndarray] = {}
        """End-effector -> its filtered F/T reading (6,), kept while its share b > 0."""
        self.offsets: dict[str, np.ndarray] = {}
        """End-effector -> how far its spring's target has yielded (3,) [m]."""
        self._reading = np.zeros(6)
        self.touching: frozenset[str] = frozenset()
        """End-effectors touching the environment (set by the simulation)."""
        self.shares: dict[str, float] = {}
        """End-effector -> the share of its F/T reading in the law now."""

    def reset(self) -> None:
        """Forget the filters and the yields (a reset or a new configuration)."""
        self.filtered.clear()
        self.offsets.clear()
        self.shares.clear()

    def yield_step(
        self,
        name: str,
        saturated: bool,
        position: np.ndarray,
        target: np.ndarray,
        max_force: float,
    ) -> None:
        """One tick of the yield of ``name``'s target.

        A limb gives way when it is ``saturated``, touches nothing and its spring
        is stretched beyond ``max_force`` / K (the end-effector at ``position``
        pulled further than the limb could bring it back). From then on, while it
        stays saturated, the target slides towards the end-effector at
        :data:`YIELD_RATE`: the limb goes limp instead of fighting a load it
        cannot hold. Once it is no longer saturated the target slides back, ten
        times slower; the yield ends when it is back (within 1 mm)."""
        offset = self.offsets.get(name)
        free = saturated and name not in self.touching
        if offset is None:
            stiffness = self._gain_floats[0]
            if not free or max_force <= 0 or stiffness <= 0:
                return
            if float(np.linalg.norm(position - target)) * stiffness <= max_force:
                return
            offset = self.offsets[name] = np.zeros(3)
        if free:
            offset += min(1.0, YIELD_RATE * self.dt) * (position - target - offset)
        else:
            offset *= 1.0 - min(1.0, RETURN_SHARE * YIELD_RATE * self.dt)
            if float(np.dot(offset, offset)) < YIELD_END**2:
                del self.offsets[name]

    def compute(
        self,
        dyn: RobotDynamics,
        end_effectors: Mapping[str, EndEffector],
        names: Sequence[str],
        rows: Sequence[int],
        gains: BalanceGains,
        com: tuple[float, float, float],
    ) -> Wrench6:
        """F_int of ``names`` (``rows``: their indices in ``dyn.twists``) for the
        torques (:attr:`wrenches`, −F_cmd of the yielded springs) and the total
        the balancing law uses (force, moment at the CoM ``com`` [m]; measured
        in the share β), world axes [N, N·m]."""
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
        beta = gains.measured_interaction if self.sensor is not None else 0.0
        alpha = self.dt / (SENSOR_TIME_CONSTANT + self.dt)
        share_step = SHARE_RATE * self.dt
        shares, touching = self.shares, self.touching
        offsets, law = self.offsets, self.law_wrenches
        rot_error = self._rot_error
        twists = dyn.twists
        wrenches = self.wrenches
        cx, cy, cz = com
        sfx = sfy = sfz = smx = smy = smz = 0.0
        for j, name in enumerate(names):
            ee = end_effectors[name]
            px, py, pz = dyn.frame_position(name).tolist()
            target = ee.target_position
            offset = offsets.get(name)
            if offset is not None:
                target = target + offset
            tx, ty, tz = target.tolist()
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
            # b's goal: β while the limb gives way (or comes back) and touches
            # nothing, else 0 (the paper's −F_cmd)
            goal = beta if name in offsets and name not in touching else 0.0
            if goal == 0.0 and not shares.get(name):
                # b stays 0: the law is −F_cmd and the reading is not needed (the
                # filter restarts from the reading when b next rises from 0; the
                # usual tick, ≈ 10 µs less with two hands)
                shares[name] = 0.0
                self.filtered.pop(name, None)
                law[j] = wrenches[j]
            elif beta > 0:  # the law's F_int: (1 − b)(−F_cmd) + b F_meas
                assert self.sensor is not None
                self.sensor(name, self._reading)
                filt = self.filtered.get(name)
                if filt is None:
                    filt = self.filtered[name] = self._reading.copy()
                else:
                    filt += alpha * (self._reading - filt)
                b = shares.get(name, goal)
                b += max(-share_step, min(share_step, goal - b))
                shares[name] = b
                mixed = (1.0 - b) * wrenches[j] + b * filt
                law[j] = mixed
                fx, fy, fz, mx, my, mz = mixed.tolist()
            else:
                law[j] = wrenches[j]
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
