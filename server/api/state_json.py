"""The JSON the API answers with: the state snapshot, and the contact state shared
by concurrent pollers."""

from __future__ import annotations

import math
import threading
from typing import Any

from server.sim.commands import GetContactState
from server.sim.handle import SimulationHandle
from server.sim.values import BalanceHealth, StateSnapshot

CONTACTS_MAX_AGE = 0.1
"""GET /api/contacts answers are reused for this long in simulated time [s]
after the one that computed them."""


def snapshot_json(snap: StateSnapshot, running: bool = True) -> dict[str, Any]:
    """The public JSON form of a snapshot (units: m, rad, s, N, N·m); ``status``
    is ``stopped`` while the simulation does not run (the snapshot is then the
    last one it published)."""
    return {
        "time": snap.time,
        "step": snap.step,
        "status": snap.status if running else "stopped",
        "fall_reason": snap.fall_reason,
        "last_fault": jsonable(snap.last_fault.as_json())
        if snap.last_fault is not None
        else None,
        "faults": dict(snap.faults),
        "controller_fault": snap.controller_fault,
        "auto_reset": snap.auto_reset,
        "realtime_factor": snap.realtime_factor,
        "target_realtime_factor": snap.target_realtime_factor,
        "scenario": snap.scenario,
        "variant": snap.variant,
        "base": {
            "position": snap.base_position.tolist(),
            "quaternion_wxyz": snap.base_quat_wxyz.tolist(),
        },
        "com": snap.com.tolist(),
        "com_velocity": snap.com_velocity.tolist(),
        "joints": dict(zip(snap.joint_names, snap.joint_angles.tolist(), strict=True)),
        "joint_torques": dict(
            zip(snap.joint_names, snap.joint_torques.tolist(), strict=True)
        ),
        "foot_wrenches": {k: v.tolist() for k, v in snap.foot_wrenches.items()},
        "controller": jsonable(snap.controller.as_json()),
        "com_desired": jsonable(snap.controller.com_desired),
        "forces": [f.as_json() for f in snap.forces],
        "health": health_json(snap.health),
    }


def health_json(health: BalanceHealth) -> dict[str, Any]:
    """What is about to give way, for scripts (see server/sim/balance_health.py)."""
    return jsonable(
        {
            "margin": health.margin,
            "margin_commanded": health.margin_commanded,
            "margin_measured": health.margin_measured,
            "unknown_force": health.unknown_force,
            "saturated_joints": list(health.saturated),
            "alerts": [
                {
                    "kind": a.kind,
                    "severity": a.severity,
                    "since": a.since,
                    "message": a.message,
                }
                for a in health.alerts
            ],
        }
    )


def jsonable(value: Any) -> Any:
    """Replace non-finite floats by None so the JSON stays standard."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


class ContactsCache:
    """The last ``GET /api/contacts`` answer, while it is still the current one.

    The answer evaluates H and its minimizer for every candidate configuration,
    ≈ 15 ms inside the simulation thread: 10 clients polling it would cost the
    1 kHz loop a sixth of its time. It is reused within CONTACTS_MAX_AGE of
    simulated time as long as nothing changed it: no state-changing request
    (:meth:`invalidate`), the same scene, configuration, switch and status, and
    simulated time has not gone back (a reset).

    Single flight: callers that arrive while the answer is being computed wait
    for that computation instead of starting their own, so 20 concurrent pollers
    cost the simulation one computation. :attr:`computations` counts them; each
    answer carries the number of the one that made it (``computation``).
    """

    def __init__(self, sim: SimulationHandle) -> None:
        self.sim = sim
        self.generation = 0
        self.computations = 0
        """Contact-state computations run in the simulation since the start."""
        self._lock = threading.Lock()
        self._key: tuple | None = None
        self._time = 0.0
        self._value: dict[str, Any] = {}

    def invalidate(self) -> None:
        self.generation += 1

    def _current_key(self) -> tuple:
        sim = self.sim
        ctrl = sim.controller_view()
        snap = sim.snapshot
        return (
            self.generation,
            sim.scene_description.version,
            snap.scenario,
            ctrl.balancing,
            ctrl.interacting,
            ctrl.switching,
            snap.status,
        )

    def _fresh(self, key: tuple, now: float) -> bool:
        return key == self._key and 0.0 <= now - self._time < CONTACTS_MAX_AGE

    def get(self) -> dict[str, Any]:
        with self._lock:  # one computation at a time; the waiters reuse it
            key = self._current_key()
            if not self._fresh(key, self.sim.snapshot.time):
                generation = self.generation
                value = jsonable(self.sim.run(GetContactState()).as_json())
                self.computations += 1
                value["computation"] = self.computations
                # the state the answer was made in (the reply follows it)
                after = self._current_key()
                self._value, self._time = value, self.sim.snapshot.time
                self._key = after if generation == self.generation else None
            return self._value
