"""What the simulation does when something goes wrong in its loop: the one record
of every fault (``last_fault``, ``faults`` in the state), safe torques while the
controller fails, and the physics checks after each step.

README "Faults" lists what the lab does for each kind; tests/sim/test_faults.py
injects each one.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Literal

import mujoco
import numpy as np

from server.core.types import FloatArray
from server.sim.values import Fault

log = logging.getLogger("server.sim")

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


class FaultLog:
    """Every fault since start: the newest one and a count per kind."""

    def __init__(self) -> None:
        self.last_fault: Fault | None = None
        """The newest fault; survives resets."""
        self.counts: dict[str, int] = {}
        """Faults per kind; replaced, never mutated (snapshots share it)."""
        self._logged = 0.0

    def record(
        self,
        kind: FaultKind,
        message: str,
        sim_time: float,
        exc: BaseException | None = None,
    ) -> None:
        """Remember and log a fault (a repeating one at most every FAULT_LOG_PERIOD;
        falls are logged where they are detected)."""
        t = float(sim_time) if math.isfinite(sim_time) else None
        counts = dict(self.counts)
        counts[kind] = counts.get(kind, 0) + 1
        self.counts = counts
        self.last_fault = Fault(kind, message, t, time.time(), counts[kind])
        if kind == "fall":
            return
        now = time.monotonic()
        if now - self._logged >= FAULT_LOG_PERIOD:
            self._logged = now
            log.error(
                "%s fault at t = %s s (%d so far): %s",
                kind,
                "?" if t is None else f"{t:.3f}",
                counts[kind],
                message,
                exc_info=exc,
            )


class GuardedController:
    """The controller's torques, or safe torques while it fails.

    Safe torques: the last good torques, decaying (SAFE_TORQUE_DECAY per tick),
    plus joint damping, within the effort limits — the robot holds its posture
    for a moment instead of dropping, and the simulation thread goes on.
    """

    def __init__(
        self,
        controller: Any,
        effort_limits: FloatArray,
        faults: FaultLog,
    ) -> None:
        self._controller = controller
        """Anything with ``compute(q, v) -> tau`` (looked up every tick)."""
        self._limits = effort_limits
        self._faults = faults
        self.fault: str | None = None
        """The controller's error while it fails (safe torques applied), else None."""
        self._good = np.zeros(len(effort_limits))

    def reset(self) -> None:
        self.fault = None
        self._good[:] = 0.0

    def torques(
        self, q: FloatArray, v: FloatArray, out: FloatArray, sim_time: float
    ) -> None:
        """Write this tick's joint torques into ``out``."""
        try:
            tau = self._controller.compute(q, v)
            if not math.isfinite(tau.sum()):  # one reduction, not isfinite + all
                raise FloatingPointError("controller returned non-finite torques")
            out[:] = tau
        except Exception as exc:  # the loop must go on
            message = f"{type(exc).__name__}: {exc}"
            if self.fault is None:
                self._faults.record("controller", message, sim_time, exc)
            self.fault = message
            self._good *= SAFE_TORQUE_DECAY
            np.clip(
                self._good - SAFE_JOINT_DAMPING * v[6:],
                -self._limits,
                self._limits,
                out=out,
            )
            return
        if self.fault is not None:
            log.warning("Controller recovered at t = %.3f s", sim_time)
            self.fault = None
        self._good[:] = out


def physics_fault(warnings: Any, data: mujoco.MjData) -> str | None:
    """Why the state after a step is garbage (a MuJoCo warning, a non-finite
    state), or None. ``warnings``: ``data.warning.number`` (a live view)."""
    warned = [i for i in PHYSICS_WARNINGS if warnings[i]]
    if warned:
        names = ", ".join(
            f"{mujoco.mjtWarning(i).name} (info {data.warning[i].lastinfo})"
            for i in warned
        )
        return f"MuJoCo warning {names}"
    # one sum: NaN or ±inf anywhere makes it non-finite (1.4 µs against 6.8 µs
    # for isfinite + all, every tick). qpos alone: the step integrates qpos with
    # the new qvel, so a non-finite qvel makes qpos non-finite in the same step
    if not math.isfinite(data.qpos.sum()):
        return "non-finite qpos or qvel"
    return None
