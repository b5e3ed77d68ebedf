"""Timed scenario events and end-effector trajectories, run by the simulation thread.

Events fire when simulated time reaches them; a refused event is logged and never
stops the loop. ``move`` drives an interaction end-effector's compliance target
along a straight line with a smoothstep profile (zero velocity at both ends).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from server.control.balance_controller import BalanceController
from server.core.errors import BalanceLabError, CommandError
from server.core.types import FloatArray
from server.scenarios.loading import (
    AttachAction,
    ClearForcesAction,
    Event,
    ForceAction,
    ModeAction,
    MoveAction,
    Scenario,
    SwitchAction,
)

if TYPE_CHECKING:
    from server.sim.loop import Simulation

log = logging.getLogger("server.sim")

MAX_TARGET = 5.0
"""Largest |coordinate| of a move target [m]."""
MAX_MOVE_DURATION = 600.0
"""Longest move [s]."""


class EndEffectorMoves:
    """Straight-line moves of interaction end-effectors' compliance targets."""

    def __init__(self, controller: BalanceController) -> None:
        self.ctrl = controller
        self._moves: dict[str, tuple[FloatArray, FloatArray, float, float]] = {}
        self.start_targets: dict[str, FloatArray] = {}
        """Each end-effector's target at the last reset (``offset`` moves)."""

    def reset(self) -> None:
        self._moves = {}
        self.start_targets = {
            name: ee.target_position.copy() for name, ee in self.ctrl.ee.items()
        }

    @property
    def moving(self) -> tuple[str, ...]:
        """End-effectors being moved now."""
        return tuple(sorted(self._moves))

    def move(self, name: str, target: object, duration: float, now: float) -> None:
        """Move ``name``'s compliance target to ``target`` [m] (world) along a
        smooth straight line in ``duration`` [s]."""
        ctrl = self.ctrl
        if name not in ctrl.ee:
            raise CommandError(
                f"Unknown end-effector '{name}'; valid: {', '.join(ctrl.ee)}"
            )
        if name not in ctrl.interacting:
            raise CommandError(
                f"'{name}' is balancing; only interaction end-effectors "
                f"({', '.join(ctrl.interacting) or 'none'}) can move"
            )
        try:
            goal = np.asarray(target, dtype=float)
        except (TypeError, ValueError):
            goal = np.full(1, np.nan)
        if (
            goal.shape != (3,)
            or not np.all(np.isfinite(goal))
            or np.abs(goal).max() > MAX_TARGET
        ):
            raise CommandError(
                f"target must be 3 finite numbers within {MAX_TARGET:g} m, "
                f"got {target!r}"
            )
        if not (
            isinstance(duration, int | float)
            and math.isfinite(duration)
            and 0 < duration <= MAX_MOVE_DURATION
        ):
            raise CommandError(
                f"duration must be in (0, {MAX_MOVE_DURATION:g}] s, got {duration!r}"
            )
        start = ctrl.ee[name].target_position.copy()
        self._moves[name] = (start, goal, now, float(duration))

    def advance(self, now: float) -> None:
        if not self._moves:
            return
        done = []
        for name, (start, goal, t0, duration) in self._moves.items():
            s = min(1.0, max(0.0, (now - t0) / duration))
            s = s * s * (3.0 - 2.0 * s)  # smoothstep: zero velocity at both ends
            self.ctrl.ee[name].target_position[:] = start + s * (goal - start)
            if now - t0 >= duration:
                done.append(name)
        for name in done:
            del self._moves[name]


class ScenarioScript:
    """The timed events of a scenario, fired through the simulation's commands."""

    def __init__(self, spec: Scenario | None) -> None:
        self.spec = spec
        self._next = 0
        self.log: list[str] = []
        """What fired (or was refused) and when."""
        self._handlers: dict[type, Callable[[Simulation, Any], None]] = {
            ForceAction: _force,
            ClearForcesAction: lambda sim, a: sim.clear_forces(),
            MoveAction: _move,
            SwitchAction: lambda sim, a: sim.start_contact_switch(a.configuration),
            ModeAction: lambda sim, a: sim.configure_controller(a.mode, {}),
            AttachAction: lambda sim, a: sim.attach_object(a.object, a.to),
        }

    def reset(self) -> None:
        self._next = 0
        self.log = []

    def run_due(self, sim: Simulation, now: float) -> None:
        """Fire every event whose time has come."""
        spec = self.spec
        if spec is None:
            return
        while (
            self._next < len(spec.events) and spec.events[self._next].time <= now + 1e-9
        ):
            event = spec.events[self._next]
            self._next += 1
            try:
                self._fire(sim, event)
                self.log.append(f"{now:.3f} {event.name} {event.action}")
            except BalanceLabError as exc:  # a scenario event must never stop the loop
                log.warning("Scenario event at t = %.2f s refused: %s", event.time, exc)
                self.log.append(f"{now:.3f} {event.name} refused: {exc}")

    def _fire(self, sim: Simulation, event: Event) -> None:
        self._handlers[type(event.action)](sim, event.action)


def _force(sim: Simulation, a: ForceAction) -> None:
    source = f"scenario:{a.body}"
    sim.add_force(
        a.body, a.force, a.point, a.duration, source, replaces=(source,), ramp=a.ramp
    )


def _move(sim: Simulation, a: MoveAction) -> None:
    if a.target is not None:
        goal = np.array(a.target)
    else:
        goal = sim.moves.start_targets[a.end_effector] + np.array(a.offset)
    sim.move_end_effector(a.end_effector, goal, a.duration)
