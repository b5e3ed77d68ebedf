"""The commands a simulation runs: one named, typed, picklable value per action.

The view and the API build these and hand them to a
:class:`~server.sim.handle.SimulationHandle`; the simulation runs
:meth:`Command.apply` in its own thread, between two ticks, on its loop object
(:class:`server.sim.loop.Simulation`). A command validates first and mutates after,
so one that raises changes nothing. Plain dataclasses of plain values: they cross
the pipe to the simulation process with the standard ``pickle``.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np

from server.core.errors import LoadInProgress
from server.stability.actuation import moved_to_point

if TYPE_CHECKING:  # the loop is the simulation's own; readers never import it
    from server.sim.loop import Simulation
    from server.sim.values import ContactState

T = TypeVar("T")


class Command(Generic[T]):
    """An action on the simulation; ``apply`` runs in the simulation thread."""

    def apply(self, sim: Simulation) -> T:
        raise NotImplementedError


@dataclass(frozen=True)
class Reset(Command[None]):
    """Back to the start pose at t = 0 (``POST /api/reset``)."""

    def apply(self, sim: Simulation) -> None:
        sim.reset()


@dataclass(frozen=True)
class SetPaused(Command[None]):
    """Freeze or continue simulated time (``POST /api/pause``, ``/api/resume``)."""

    paused: bool

    def apply(self, sim: Simulation) -> None:
        sim.set_paused(self.paused)


@dataclass(frozen=True)
class SetRealtimeFactor(Command[None]):
    """Pacing: simulated seconds per wall second, 0 = as fast as possible."""

    factor: float

    def apply(self, sim: Simulation) -> None:
        sim.set_realtime_factor(self.factor)


@dataclass(frozen=True)
class ConfigureController(Command[None]):
    """Controller mode and/or gains by name; all-or-nothing."""

    mode: str | None = None
    gains: tuple[tuple[str, float], ...] = ()
    actuation_aware: bool | None = None
    """Turn the actuation-aware contact sets on or off (None: unchanged)."""
    auto_contacts: bool | None = None
    """Turn the automatic contact choice on or off (None: unchanged)."""

    def apply(self, sim: Simulation) -> None:
        sim.configure_controller(
            self.mode, dict(self.gains), self.actuation_aware, self.auto_contacts
        )


@dataclass(frozen=True)
class RunningStance(Command[dict[str, Any]]):
    """The running robot's balancing stance as plain values, for the analysis API:
    each contact (pose, sole, friction, force bounds) with its limb's actuation
    set at this posture (eq. A1: Jacobian, weight, effort limits at the shares
    the controller uses), the mass, the CoM and the interaction wrench at the
    origin — whether or not the controller itself uses the actuation sets."""

    def apply(self, sim: Simulation) -> dict[str, Any]:
        ctrl = sim.balance_controller
        names = ctrl.balancing
        limbs = ctrl.limb_actuations(names)
        contacts = []
        for c in ctrl.contacts:
            offset = c.position - ctrl.dyn.frame_position(c.name)
            limb = moved_to_point(limbs[c.name], offset)  # to the contact point
            contacts.append(
                {
                    "name": c.name,
                    "position": c.position.tolist(),
                    "rotation": c.rotation.tolist(),
                    "half_extents": list(c.half_extents),
                    "friction": c.friction,
                    "min_normal_force": c.min_normal_force,
                    "max_normal_force": c.max_normal_force,
                    "torsion": c.torsion,
                    "actuation": {
                        "jacobian": limb.jacobian.tolist(),
                        "gravity_torque": limb.gravity_torque.tolist(),
                        "effort_limit": limb.effort_limit.tolist(),
                    },
                }
            )
        pot = ctrl.potential
        w_int = (
            pot.interaction_wrench_at_origin if pot is not None else np.zeros(6)
        ).tolist()
        return {
            "contacts": contacts,
            "mass": float(ctrl.mass),
            "com": ctrl.dyn.com.tolist(),
            "interactions": [
                {"point": [0.0, 0.0, 0.0], "force": w_int[:3], "torque": w_int[3:]}
            ],
        }


@dataclass(frozen=True)
class AddForce(Command[None]):
    """An external force on a robot link (``POST /api/forces``).

    ``replaces``: sources whose forces this one replaces (a GUI slider replaces
    its own previous force; a preset on both hands replaces its earlier pair).
    """

    body: str
    force: tuple[float, float, float]
    point: tuple[float, float, float] | None = None
    duration: float | None = None
    source: str = "api"
    replaces: tuple[str, ...] = ()

    def apply(self, sim: Simulation) -> None:
        sim.add_force(
            self.body,
            self.force,
            self.point,
            self.duration,
            source=self.source,
            replaces=self.replaces,
        )


@dataclass(frozen=True)
class AddForces(Command[None]):
    """Several forces at once, all validated before any is applied."""

    forces: tuple[AddForce, ...]

    def apply(self, sim: Simulation) -> None:
        sim.add_forces(
            [
                (f.body, f.force, f.point, f.duration, f.source, f.replaces)
                for f in self.forces
            ]
        )


@dataclass(frozen=True)
class ClearForces(Command[None]):
    """Remove the forces of ``source`` (all forces when None)."""

    source: str | None = None

    def apply(self, sim: Simulation) -> None:
        sim.clear_forces(self.source)


@dataclass(frozen=True)
class MoveEndEffector(Command[None]):
    """Move an interaction end-effector's compliance target along a line."""

    end_effector: str
    target: tuple[float, float, float]
    duration: float

    def apply(self, sim: Simulation) -> None:
        sim.move_end_effector(self.end_effector, self.target, self.duration)


@dataclass(frozen=True)
class SwitchContacts(Command[dict[str, Any]]):
    """Start Algorithm 1 towards ``configuration``; the switch as JSON."""

    configuration: tuple[str, ...]

    def apply(self, sim: Simulation) -> dict[str, Any]:
        return sim.start_contact_switch(self.configuration)


@dataclass(frozen=True)
class GetContactState(Command["ContactState"]):
    """What ``GET /api/contacts`` reports (candidate configurations and H)."""

    def apply(self, sim: Simulation) -> ContactState:
        return sim.contact_state()


@dataclass(frozen=True)
class LoadScenario(Command[None]):
    """Replace the scene and scenario by scenario ``name`` (a file stem), then reset."""

    name: str

    def apply(self, sim: Simulation) -> None:
        sim.load_scenario(self.name)


class OneLoadAtATime:
    """Lets one scenario load run at a time through a handle: a second one, from
    the API or a viewer, is refused at once (:class:`LoadInProgress`, HTTP 409)
    instead of queueing a load of seconds behind the first. Both handles
    (the loop and the child-process proxy) run every command through it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.current: str | None = None
        """The scenario being loaded, or None."""

    @contextmanager
    def guard(self, command: Command[Any]) -> Iterator[None]:
        """Hold the load slot while ``command`` runs, if it is a load."""
        if not isinstance(command, LoadScenario):
            yield
            return
        if not self._lock.acquire(blocking=False):
            raise LoadInProgress(
                f"'{self.current or 'another scenario'}' is being loaded; one "
                "scenario load at a time: retry when it is done (GET /api/state "
                "says which scenario runs)"
            )
        try:
            self.current = command.name
            yield
        finally:
            self.current = None
            self._lock.release()
