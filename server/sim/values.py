"""The values a simulation hands its readers: state snapshots, the controller as a
value, and the description of the scene (what the view draws).

Readers (the viser streaming thread, the API) take the newest snapshot by reading
one attribute — an atomic reference swap under the GIL — and never hold a lock
across a frame. Arrays in a snapshot are read-only copies. Every value here is
picklable with the standard library (the simulation may run in another process)
and imports neither MuJoCo nor Pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from server.control.diagnostics import ControllerDiagnostics
from server.core.types import FloatArray

Status = Literal["standing", "fallen", "fault", "paused"]
"""``fault``: the controller fails and safe torques are applied (see
``controller_fault``); physics faults reset at once and show in ``last_fault``."""


def frozen_copy(array: npt.ArrayLike) -> FloatArray:
    """A read-only float copy of ``array``."""
    out = np.array(array, dtype=float)
    out.flags.writeable = False
    return out


Severity = Literal["warning", "danger"]


@dataclass(frozen=True)
class Alert:
    """One thing about to give way, for the status panel and ``GET /api/state``."""

    kind: Literal[
        "joint_limit",
        "qp_relaxed",
        "unknown_force",
        "foot_slip",
        "hand_lag",
        "limb_yield",
    ]
    message: str
    """In words a student understands, with the figures."""
    since: float
    """Simulated time when it started [s]."""
    severity: Severity


@dataclass(frozen=True)
class BalanceHealth:
    """The checks' result at one instant (a value: it crosses processes)."""

    margin_commanded: float | None
    """min d_i [N] of the balancing wrench the controller commands (its own view)."""
    margin_measured: float | None
    """min d_i [N] of the contact wrench the sensors measure; None when it cannot
    be measured (no GIWC)."""
    unknown_force: float
    """|measured − commanded| total foot force [N]."""
    saturated: tuple[str, ...]
    """Joints at their effort limits now."""
    alerts: tuple[Alert, ...]

    @property
    def margin(self) -> float | None:
        """The margin to show: the smaller of the commanded and measured ones."""
        values = [
            m for m in (self.margin_commanded, self.margin_measured) if m is not None
        ]
        return min(values) if values else None


HEALTHY = BalanceHealth(None, None, 0.0, (), ())
"""Nothing checked yet."""


@dataclass(frozen=True)
class StateSnapshot:
    """Everything a reader may know about the simulation at one instant."""

    time: float
    """Simulation time [s]."""
    step: int
    """Physics steps since the last reset."""
    status: Status
    fall_reason: str | None
    last_fault: Fault | None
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
    controller: ControllerDiagnostics = field(
        default_factory=lambda: ControllerDiagnostics(mode="giwc")
    )
    """The controller's mode and its last tick's values."""
    forces: tuple[ForceView, ...] = ()
    """Active external forces."""
    health: BalanceHealth = HEALTHY
    """What is about to give way (server/sim/balance_health.py)."""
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
    """The stance's :class:`~server.stability.giwc.Giwc` (None without a
    potential); the same object until the stance changes, so readers may key
    caches on its identity."""
    mass: float
    """Robot mass [kg]."""
    active: bool
    """The balance controller drives the robot (not the standing controller)."""
    actuation_aware: bool = False
    """The contact sets include the limbs' actuation sets (eq. A2)."""
    auto_contacts: bool = False
    """The automatic contact choice is on (server/sim/contacts.py)."""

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
            self.actuation_aware,
            self.auto_contacts,
        )


@dataclass(frozen=True)
class Fault:
    """One fault of the simulation loop (README, "Faults")."""

    kind: str
    """``controller``, ``physics``, ``loop`` or ``fall``."""
    message: str
    time: float | None
    """Simulated time [s] (None if it was not finite)."""
    wall_time: float
    """Unix time [s]."""
    count: int
    """Faults of this kind so far, this one included."""

    def as_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "message": self.message,
            "time": self.time,
            "wall_time": self.wall_time,
            "count": self.count,
        }


@dataclass(frozen=True)
class ForceView:
    """An external force acting now (``GET /api/forces``)."""

    body: str
    """The body or alias it was applied to."""
    force: tuple[float, float, float]
    """[N] world axes (its full size; a ramp scales what acts)."""
    point: tuple[float, float, float]
    """[m] application point in the body frame."""
    remaining: float | None
    """[s] of simulated time until it stops; None = until cleared."""
    source: str

    def as_json(self) -> dict[str, Any]:
        return {
            "body": self.body,
            "force": list(self.force),
            "point": list(self.point),
            "remaining": self.remaining,
            "source": self.source,
        }


@dataclass(frozen=True)
class Candidate:
    """A contact configuration the in-contact end-effectors allow (Fig. 8)."""

    configuration: tuple[str, ...]
    reachable: bool
    """A switch to it (Algorithm 1) may start now."""
    reason: str | None
    """Why not, in words (None when reachable)."""
    potential: float | None = None
    """H at the current CoM [1/N] (inf outside its GIWC); None if not evaluated."""
    optimal_com_xy: tuple[float, float] | None = None
    """argmin H (eq. 16) under the current forces [m], if feasible."""
    optimal_potential: float | None = None
    """H at that optimum [1/N]: the configuration's best balance, the key the list
    is ranked by (inf when infeasible; None if not evaluated)."""
    touchdown: tuple[str, ...] = ()
    """End-effectors a switch to it first puts back where they left their support
    (a lifted foot onto its spot on the floor), before Algorithm 1 starts."""


@dataclass(frozen=True)
class ContactState:
    """What ``GET /api/contacts`` reports."""

    in_contact: tuple[str, ...]
    """End-effectors touching something that is not the robot."""
    active: tuple[str, ...]
    """The balancing configuration."""
    interacting: tuple[str, ...]
    switch: Any
    """The running switch's :class:`~server.control.diagnostics.SwitchDiagnostics`,
    or None."""
    configurations: tuple[Candidate, ...]
    """The active configuration and the few offered ones (server/sim/contacts.py:
    the way back of the last switch, then the best by optimal H)."""
    touchdown: tuple[str, ...] = ()
    """End-effectors being put back down before a requested switch starts."""
    auto: bool = False
    """The automatic contact choice is on (server/sim/contacts.py)."""
    auto_reason: str | None = None
    """Why its last switch started, in words (None: none yet)."""

    def as_json(self) -> dict[str, Any]:
        return {
            "auto": self.auto,
            "auto_reason": self.auto_reason,
            "in_contact": list(self.in_contact),
            "active": list(self.active),
            "interacting": list(self.interacting),
            "switch": self.switch.as_json() if self.switch is not None else None,
            "touchdown": list(self.touchdown),
            "configurations": [
                {
                    "configuration": list(c.configuration),
                    "reachable": c.reachable,
                    "reason": c.reason,
                    "potential": c.potential,
                    "optimal_com_xy": list(c.optimal_com_xy)
                    if c.optimal_com_xy is not None
                    else None,
                    "optimal_potential": c.optimal_potential,
                    "touchdown": list(c.touchdown),
                }
                for c in self.configurations
            ],
        }


@dataclass(frozen=True)
class BodyNode:
    """One scene node of the kinematic tree: a moving MuJoCo body and its geometry.

    Bodies welded to a moving body (no joint: TALOS's grippers, F/T sensors, IMU)
    are merged into it, so they cost no messages of their own.
    """

    body_id: int
    """The moving MuJoCo body the node follows."""
    parent_id: int
    """Body id of the parent node (0 = the world)."""
    name: str
    """Scene-node path, e.g. ``/robot/b1/b2``: viser composes the parents' poses."""
    link: str
    """MuJoCo body name (drag-to-push applies forces to it)."""
    vertices: npt.NDArray[np.float32] | None
    """(v, 3) merged visual geometry in the body frame [m], or None (frame only)."""
    faces: npt.NDArray[np.int32] | None
    color: tuple[int, int, int]
    in_robot: bool


@dataclass(frozen=True)
class StaticBox:
    """A fixed box of the world (a wall, a fixed table)."""

    name: str
    size: FloatArray
    """(3,) full extents [m]."""
    position: FloatArray
    """(3,) centre in the world [m]."""
    color: tuple[int, int, int]


@dataclass(frozen=True)
class SceneDescription:
    """What a viewer needs to draw the current scene, as data: built where the
    MuJoCo model lives, sent to wherever the view runs."""

    version: int
    """Incremented whenever a new model is loaded (viewers rebuild meshes)."""
    scenario: Any
    """The :class:`~server.scenarios.loading.Scenario` running."""
    nbody: int
    """Bodies of the MuJoCo model (the length of a snapshot's body arrays)."""
    nodes: tuple[BodyNode, ...]
    """Moving bodies, parents before children."""
    static_boxes: tuple[StaticBox, ...]
    sites: dict[str, tuple[int, FloatArray]]
    """Site name -> (body id, (3,) offset in the body frame [m])."""
    body_ids: dict[str, int]
    """Body name or alias (``right_hand``, ``torso``…) -> body id."""
    robot_bodies: tuple[str, ...]
    """Robot links an external force may act on."""
    body_aliases: dict[str, str]
    """Alias -> robot link, as accepted by forces."""
    end_effectors: tuple[tuple[str, str], ...]
    """(name, kind) of each end-effector of the robot config (kind: foot/hand)."""
