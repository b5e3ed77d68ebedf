"""External forces on robot links: API pushes, GUI sliders, drag-to-push.

A force is attached to a point fixed in a body (body frame) and applied every tick
through MuJoCo's ``xfrc_applied`` (a force at the body's CoM plus the torque that
moves it to the point). Forces may expire after a duration of simulated time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from server.core.errors import CommandError
from server.core.types import FloatArray
from server.sim.values import ForceView

MAX_FORCE = 2500.0
"""Largest accepted force magnitude [N] (about 2.8 times TALOS's weight)."""
MAX_POINT_OFFSET = 1.0
"""Largest accepted application-point offset from the body origin [m]."""
MAX_DURATION = 3600.0
"""Longest accepted duration [s] of simulated time."""


@dataclass(frozen=True)
class ExternalForce:
    """One force on one body; all fields validated."""

    name: str
    """What the user called the body (alias or link name)."""
    body_id: int
    force: FloatArray
    """(3,) [N] world axes."""
    point: FloatArray
    """(3,) [m] application point in the body frame."""
    expires_at: float | None
    """Simulation time [s] when it stops, or None for until cleared."""
    source: str = "api"
    start_time: float = 0.0
    """Simulation time [s] when it was applied."""
    ramp: float = 0.0
    """Linear ramp-in (and, with a duration, ramp-out) time [s]; 0 = a step."""

    def scale(self, now: float) -> float:
        """Ramp factor in [0, 1] at simulation time ``now``."""
        if self.ramp <= 0.0:
            return 1.0
        s = (now - self.start_time) / self.ramp
        if self.expires_at is not None:
            s = min(s, (self.expires_at - now) / self.ramp)
        return max(0.0, min(1.0, s))

    def view(self, now: float) -> ForceView:
        """The force as a value for readers, at simulation time ``now``."""
        remaining = None if self.expires_at is None else max(0.0, self.expires_at - now)
        fx, fy, fz = (float(v) for v in self.force)
        px, py, pz = (float(v) for v in self.point)
        return ForceView(self.name, (fx, fy, fz), (px, py, pz), remaining, self.source)


def robot_body_names(model: mujoco.MjModel, root_body: int) -> list[str]:
    """Names of all bodies of the robot subtree rooted at ``root_body``."""
    names = []
    for b in range(model.nbody):
        parent = b
        while parent > 0 and parent != root_body:
            parent = model.body_parentid[parent]
        if parent == root_body:
            names.append(model.body(b).name)
    return names


def make_force(
    model: mujoco.MjModel,
    valid_bodies: Sequence[str],
    aliases: Mapping[str, str],
    body: str,
    force: object,
    point: object | None,
    duration: float | None,
    now: float,
    source: str = "api",
    ramp: float = 0.0,
) -> ExternalForce:
    """Validate a force request; raise CommandError naming what is valid."""
    link = aliases.get(body, body) if isinstance(body, str) else None
    if link not in valid_bodies:
        raise CommandError(
            f"Unknown body {body!r}; valid: aliases {', '.join(aliases)} "
            "or a robot "
            f"link ({', '.join(valid_bodies[:6])}, …; GET /api/bodies lists all)"
        )
    f = _finite_vector(force, "force")
    if np.linalg.norm(f) > MAX_FORCE:
        raise CommandError(
            f"|force| = {np.linalg.norm(f):.0f} N exceeds the limit {MAX_FORCE:.0f} N"
        )
    p = np.zeros(3) if point is None else _finite_vector(point, "point")
    if np.linalg.norm(p) > MAX_POINT_OFFSET:
        raise CommandError(
            f"point must lie within {MAX_POINT_OFFSET} m of the body origin"
        )
    if duration is not None:
        if not (
            isinstance(duration, int | float)
            and math.isfinite(duration)
            and 0 < duration <= MAX_DURATION
        ):
            raise CommandError(
                f"duration must be in (0, {MAX_DURATION:.0f}] s or null, "
                f"got {duration!r}"
            )
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
    if not (isinstance(ramp, int | float) and math.isfinite(ramp) and 0 <= ramp <= 60):
        raise CommandError(f"ramp must be in [0, 60] s, got {ramp!r}")
    expires = None if duration is None else now + float(duration)
    return ExternalForce(body, body_id, f, p, expires, source, now, float(ramp))


def _finite_vector(value: object, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"{name} must be 3 finite numbers, got {value!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise CommandError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr


def apply_forces(
    model: mujoco.MjModel, data: mujoco.MjData, forces: list[ExternalForce], now: float
) -> None:
    """Write the forces into ``data.xfrc_applied`` (cleared first)."""
    data.xfrc_applied[:] = 0.0
    for ext in forces:
        b = ext.body_id
        rot = data.xmat[b].reshape(3, 3)
        point_world = data.xpos[b] + rot @ ext.point
        lever = point_world - data.xipos[b]
        f = ext.force * ext.scale(now)
        data.xfrc_applied[b, :3] += f
        data.xfrc_applied[b, 3] += lever[1] * f[2] - lever[2] * f[1]
        data.xfrc_applied[b, 4] += lever[2] * f[0] - lever[0] * f[2]
        data.xfrc_applied[b, 5] += lever[0] * f[1] - lever[1] * f[0]


MAX_FORCES = 16
"""Most external forces active at once, whoever applied them (API, GUI, scenario
events): each costs the 1 kHz loop a little every tick and the view an arrow;
the lessons and scenarios use at most 4."""


class ForceSet:
    """The external forces acting now; validated on the way in, expired and
    written into MuJoCo every tick."""

    def __init__(
        self,
        model: mujoco.MjModel,
        robot_bodies: Sequence[str],
        aliases: Mapping[str, str],
    ) -> None:
        self.model = model
        self.robot_bodies = list(robot_bodies)
        self.aliases = dict(aliases)
        self.active: list[ExternalForce] = []
        """Replaced, never mutated (snapshots and readers may hold it)."""

    def _make(self, body, force, point, duration, now, source, ramp) -> ExternalForce:
        return make_force(
            self.model,
            self.robot_bodies,
            self.aliases,
            body,
            force,
            point,
            duration,
            now,
            source,
            ramp,
        )

    def add(
        self,
        body: str,
        force: object,
        point: object | None,
        duration: float | None,
        now: float,
        source: str = "api",
        replaces: Sequence[str] = (),
        ramp: float = 0.0,
    ) -> ExternalForce:
        """Validate and add a force; the forces of ``replaces`` go."""
        ext = self._make(body, force, point, duration, now, source, ramp)
        self._replace(replaces, [ext])
        return ext

    def add_many(self, requests: Sequence[tuple], now: float) -> None:
        """(body, force, point, duration, source, replaces) each, all validated
        before any is added."""
        made = [
            self._make(body, force, point, duration, now, source, 0.0)
            for body, force, point, duration, source, _ in requests
        ]
        self._replace({s for r in requests for s in r[5]}, made)

    def _replace(self, sources: Iterable[str], new: list[ExternalForce]) -> None:
        gone = set(sources)
        kept = [f for f in self.active if f.source not in gone]
        if len(kept) + len(new) > MAX_FORCES:
            raise CommandError(
                f"at most {MAX_FORCES} external forces at once ({len(kept)} active, "
                f"{len(new)} more asked); let some expire or clear them first "
                "(DELETE /api/forces)"
            )
        self.active = [*kept, *new]

    def clear(self, data: mujoco.MjData, source: str | None = None) -> None:
        """Remove the forces of ``source`` (all when None)."""
        self.active = (
            [] if source is None else [f for f in self.active if f.source != source]
        )
        data.xfrc_applied[:] = 0.0

    def apply(self, data: mujoco.MjData) -> None:
        """Drop expired forces; write the others into ``xfrc_applied``."""
        if not self.active:
            return
        now = data.time
        kept = [f for f in self.active if f.expires_at is None or f.expires_at > now]
        if len(kept) != len(self.active):
            self.active = kept
            data.xfrc_applied[:] = 0.0
        apply_forces(self.model, data, self.active, now)

    def views(self, now: float) -> tuple[ForceView, ...]:
        return tuple(f.view(now) for f in self.active)
