"""What the simulation does when something goes wrong in its loop: controller
failures (safe torques), physics faults (MuJoCo warnings, non-finite state), and the
one record of every fault that the state reports (``last_fault``, ``faults``).

Part of :class:`server.sim.loop.Simulation` (a mixin); README "Faults" lists what
the lab does for each kind and tests/test_faults.py injects each one.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Literal

import mujoco
import numpy as np

log = logging.getLogger("server.sim.loop")

PHYSICS_WARNINGS = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_CONTACTFULL,
        mujoco.mjtWarning.mjWARN_CNSTRFULL,
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    )
)
"""MuJoCo warnings after which the state is garbage (MuJoCo itself may already
have reset to the model's default pose): the lab resets instead of streaming it."""
SAFE_TORQUE_DECAY = 0.999
"""Per-tick decay of the last good torques while the controller fails
(time constant 1 s at 1 kHz): hold the posture briefly, then go limp slowly."""
SAFE_JOINT_DAMPING = 5.0
"""Joint damping added to the safe torques while the controller fails [N·m·s/rad]."""
FAULT_LOG_PERIOD = 1.0
"""A fault repeating every tick is logged at most this often [s of wall time]."""
FaultKind = Literal["controller", "physics", "loop", "fall"]


class FaultHandlingMixin:
    """Safe torques, physics checks and the fault record of the simulation loop."""

    def _control(self) -> None:
        """Controller torques into ``self._tau``; safe torques if it fails.

        Safe torques: the last good torques, decaying (SAFE_TORQUE_DECAY per tick),
        plus joint damping, within the effort limits — the robot holds its posture
        for a moment instead of dropping, and the simulation thread goes on.
        """
        try:
            tau = self.controller.compute(self._q, self._v)
            if not math.isfinite(tau.sum()):  # one reduction, not isfinite + all
                raise FloatingPointError("controller returned non-finite torques")
            self._tau[:] = tau
        except Exception as exc:  # the loop must go on
            message = f"{type(exc).__name__}: {exc}"
            if self.controller_fault is None:
                self._record_fault("controller", message, exc)
            self.controller_fault = message
            self._good_tau *= SAFE_TORQUE_DECAY
            np.clip(
                self._good_tau - SAFE_JOINT_DAMPING * self._v[6:],
                -self.effort_limits,
                self.effort_limits,
                out=self._tau,
            )
            return
        if self.controller_fault is not None:
            log.warning("Controller recovered at t = %.3f s", self.data.time)
            self.controller_fault = None
        self._good_tau[:] = self._tau

    def _physics_ok(self) -> bool:
        """False (fault recorded) after a MuJoCo warning or a non-finite state."""
        d = self.data
        warned = [i for i in PHYSICS_WARNINGS if self._warnings[i]]
        if warned:
            names = ", ".join(
                f"{mujoco.mjtWarning(i).name} (info {d.warning[i].lastinfo})"
                for i in warned
            )
            self._record_fault("physics", f"MuJoCo warning {names}")
            return False
        # one sum per array: NaN or ±inf anywhere makes it non-finite (2.7 µs
        # against 6.8 µs for isfinite + all, every tick)
        if not math.isfinite(d.qpos.sum() + d.qvel.sum()):
            self._record_fault("physics", "non-finite qpos or qvel")
            return False
        return True

    def _record_fault(
        self, kind: FaultKind, message: str, exc: BaseException | None = None
    ) -> None:
        """Remember and log a fault (a repeating one at most every FAULT_LOG_PERIOD)."""
        t = float(self.data.time) if np.isfinite(self.data.time) else None
        counts = dict(self.fault_counts)
        counts[kind] = counts.get(kind, 0) + 1
        self.fault_counts = counts
        self.last_fault = {
            "kind": kind,
            "message": message,
            "time": t,
            "wall_time": time.time(),
            "count": counts[kind],
        }
        if kind == "fall":
            return  # _check_fall logged it
        now = time.monotonic()
        if now - self._fault_logged >= FAULT_LOG_PERIOD:
            self._fault_logged = now
            log.error(
                "%s fault at t = %s s (%d so far): %s",
                kind,
                "?" if t is None else f"{t:.3f}",
                counts[kind],
                message,
                exc_info=exc,
            )

    def _reset_after_fault(self) -> None:
        """Reset to the start pose; the fault stays in ``last_fault``."""
        try:
            self.reset()
        except Exception as exc:  # a broken reset must not kill the thread either
            self._record_fault("loop", f"reset failed: {exc}", exc)
            self.paused = True
