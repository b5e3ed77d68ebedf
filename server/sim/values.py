"""The immutable state snapshot the simulation thread publishes every tick.

Readers (the viser streaming thread, the API) take the newest snapshot by reading
one attribute — an atomic reference swap under the GIL — and never hold a lock
across a frame. Arrays in a snapshot are read-only copies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from server.core.types import FloatArray

Status = Literal["standing", "fallen", "fault", "paused"]
"""``fault``: the controller fails and safe torques are applied (see
``controller_fault``); physics faults reset at once and show in ``last_fault``."""


def frozen_copy(array: npt.ArrayLike) -> FloatArray:
    """A read-only float copy of ``array``."""
    out = np.array(array, dtype=float)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class StateSnapshot:
    """Everything a reader may know about the simulation at one instant."""

    time: float
    """Simulation time [s]."""
    step: int
    """Physics steps since the last reset."""
    status: Status
    fall_reason: str | None
    last_fault: dict[str, Any] | None
    """Newest fault: ``kind`` (controller / physics / loop / fall), ``message``,
    ``time`` [s] simulated, ``wall_time`` [s] Unix, ``count`` of that kind; it
    survives resets so a viewer sees why the robot was reset."""
    faults: dict[str, int]
    """Faults per kind since the server started."""
    controller_fault: str | None
    """The controller's error while it fails (safe torques applied), else None."""
    auto_reset: float | None
    """Reset this many simulated seconds after a fall [s]; None = off."""
    realtime_factor: float
    """Measured simulated seconds per wall-clock second (recent window)."""
    target_realtime_factor: float
    """Requested pacing; 0 means as fast as possible."""
    scenario: str
    variant: str
    base_position: FloatArray
    """(3,) [m] world."""
    base_quat_wxyz: FloatArray
    """(4,) unit quaternion, world-from-base."""
    com: FloatArray
    """(3,) [m] world."""
    com_velocity: FloatArray
    """(3,) [m/s] world."""
    joint_names: tuple[str, ...]
    joint_angles: FloatArray
    """(n,) [rad], order of ``joint_names``."""
    joint_torques: FloatArray
    """(n,) [N·m] commanded, order of ``joint_names``."""
    body_names: tuple[str, ...]
    body_xpos: FloatArray
    """(nbody, 3) [m] world positions of all MuJoCo bodies (viewer)."""
    body_xquat: FloatArray
    """(nbody, 4) w-x-y-z world orientations of all MuJoCo bodies (viewer)."""
    foot_wrenches: dict[str, FloatArray] = field(default_factory=dict)
    """Foot name -> (6,) measured wrench on the robot at the sole frame
    (force [N], moment [N·m]) in world axes, from the F/T sensors."""
    controller: dict[str, Any] = field(default_factory=dict)
    """Controller mode and diagnostics (JSON-ready)."""
    forces: tuple[dict[str, Any], ...] = ()
    """Active external forces (JSON-ready)."""
    wall_time: float = 0.0
    """time.monotonic() at publication [s]."""


@dataclass(frozen=True)
class ControllerView:
    """What readers outside the simulation thread may know of the balance
    controller: a value, rebuilt when the controller changes, never the live object
    (which the simulation thread mutates, and which lives in another process when
    the simulation runs in its own, server/sim/process.py)."""

    mode: str
    gains: Any
    """The :class:`~server.control.config.BalanceGains` in force (frozen)."""
    k_b: float
    """Gradient gain of eq. (15) for the current stance [N²]."""
    balancing: tuple[str, ...]
    interacting: tuple[str, ...]
    switching: bool
    """A contact switch (Algorithm 1) is in progress."""
    contacts: tuple[Any, ...]
    """The balancing :class:`~server.stability.contact_model.Contact` s."""
    giwc: Any
    """The stance's :class:`~server.stability.giwc.Giwc` (None without a potential); the same
    object until the stance changes, so readers may key caches on its identity."""
    mass: float
    """Robot mass [kg]."""
    active: bool
    """The balance controller drives the robot (not the standing controller)."""

    def key(self) -> tuple:
        """Every field but the contacts and the GIWC, which change together with
        a new stance: compare the GIWC by identity (``is``) besides the key."""
        return (
            self.mode,
            self.gains,
            self.k_b,
            self.balancing,
            self.interacting,
            self.switching,
            self.mass,
            self.active,
        )
