"""Timed scenario events and end-effector trajectories, run by the simulation thread.

Part of :class:`server.sim.loop.Simulation` (a mixin). Events fire when simulated
time reaches them; a refused event is logged and never stops the loop. ``move``
drives an interaction end-effector's compliance target along a straight line with
a smoothstep profile (zero velocity at both ends).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from server.core.errors import BalanceLabError, CommandError
from server.scenarios.loading import Event

log = logging.getLogger("server.sim.loop")


class ScenarioEventsMixin:
    """Scenario events (force, move, switch, mode, attach, release) and moves."""

    def move_end_effector(self, name: str, target: object, duration: float) -> None:
        """Move an interaction end-effector's compliance target to ``target`` [m]
        (world) along a smooth straight line in ``duration`` [s]."""
        ctrl = self.balance_controller
        if name not in ctrl.ee:
            raise CommandError(
                f"Unknown end-effector '{name}'; valid: {', '.join(ctrl.ee)}"
            )
        if name not in ctrl.interacting:
            raise CommandError(
                f"'{name}' is balancing; only interaction end-effectors "
                f"({', '.join(ctrl.interacting) or 'none'}) can move"
            )
        goal = np.asarray(target, dtype=float)
        if (
            goal.shape != (3,)
            or not np.all(np.isfinite(goal))
            or np.abs(goal).max() > 5.0
        ):
            raise CommandError(
                f"target must be 3 finite numbers within 5 m, got {target!r}"
            )
        if not (math.isfinite(duration) and 0 < duration <= 600):
            raise CommandError(f"duration must be in (0, 600] s, got {duration!r}")
        start = ctrl.ee[name].target_position.copy()
        self._moves[name] = (start, goal, self.data.time, float(duration))

    def _advance_moves(self) -> None:
        now = self.data.time
        done = []
        for name, (start, goal, t0, duration) in self._moves.items():
            s = min(1.0, max(0.0, (now - t0) / duration))
            s = s * s * (3.0 - 2.0 * s)  # smoothstep: zero velocity at both ends
            self.balance_controller.ee[name].target_position[:] = start + s * (
                goal - start
            )
            if now - t0 >= duration:
                done.append(name)
        for name in done:
            del self._moves[name]

    def _run_events(self) -> None:
        spec = self.scenario_spec
        assert spec is not None
        while (
            self._next_event < len(spec.events)
            and spec.events[self._next_event].time <= self.data.time + 1e-9
        ):
            event = spec.events[self._next_event]
            self._next_event += 1
            try:
                self._apply_event(event)
                self.event_log.append(
                    f"{self.data.time:.3f} {event.action} {event.params}"
                )
            except BalanceLabError as exc:  # a scenario event must never stop the loop
                log.warning("Scenario event at t = %.2f s refused: %s", event.time, exc)
                self.event_log.append(
                    f"{self.data.time:.3f} {event.action} refused: {exc}"
                )

    def _apply_event(self, event: Event) -> None:
        p = event.params
        if event.action == "force":
            self.add_force(
                p["body"],
                p["force"],
                p.get("point"),
                p.get("duration"),
                source=f"scenario:{p['body']}",
                replace_same_source=True,
                ramp=p.get("ramp", 0.0),
            )
        elif event.action == "clear_forces":
            self.clear_forces()
        elif event.action == "move":
            name = p["end_effector"]
            goal = (
                np.array(p["target"])
                if "target" in p
                else self._move_start[name] + np.array(p["offset"])
            )
            self.move_end_effector(name, goal, p["duration"])
        elif event.action == "switch":
            self.start_contact_switch(p["configuration"])
        elif event.action == "mode":
            self.balance_controller.set_mode(p["mode"])
        elif event.action in ("attach", "release"):
            self.attachments.attach(self.data, p["object"], p["to"])
