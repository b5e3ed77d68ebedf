"""Which end-effectors touch the world, and the contact switches that allows.

Contacts are read from MuJoCo's contact list with their normals, which the
controller uses to orient new contact frames. Only a surface that can carry load
(:func:`carries_load`: the floor, a fixed wall or table) is a support; a free
object — a table that slides, a box that is carried — never is.

The configurations offered for ``POST /api/contacts/switch`` (Algorithm 1) are few
and sensible (:meth:`ContactTracker.contact_state`): every combination of supported
end-effectors with at least one foot has its GIWC potential H (kept for the H plot,
Fig. 8); of those with a feasible optimum (a finite min H under the current forces,
eq. 16, the way the controller computes it for a switch), the list offers the way
back of the last switch and the way home (on all feet), then the best others by
that optimal H, at most :data:`MAX_OFFERED` besides the active one.

Every switch has a way back: an end-effector that leaves the support keeps the spot
where it left it; a configuration that needs it again is offered, and choosing it
first puts it back down there (over the spot, then onto it, pressing lightly) and
starts Algorithm 1 once it touches.

**Automatic contact choice** (beyond the paper; off by default, ``auto``): every
:data:`AUTO_PERIOD` ticks, among the configurations of end-effectors on a support
now (no touchdown) that keep every balancing foot down (lifting a foot stays the
user's choice), the one of lowest optimal H under the current forces (eq. 16) is
chosen when it is lower than the active one's by :data:`AUTO_HYSTERESIS` and has
stayed so for :data:`AUTO_DWELL`; Algorithm 1 then starts towards it — never while
a switch or a touchdown runs, nor within :data:`AUTO_REST` of one.
:attr:`ContactTracker.auto_reason` says why the last one started.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from server.control.balance_controller import BalanceController
from server.core.errors import BalanceLabError, CommandError
from server.core.types import FloatArray
from server.sim.events import EndEffectorMoves
from server.sim.values import Candidate, ContactState

log = logging.getLogger("server.sim")

MAX_OFFERED = 4
"""Configurations offered besides the active one."""
CLEARANCE = 0.03
"""A touchdown first goes this far off the spot, along the surface normal [m]."""
PRESS = 0.01
"""... then to this far into the surface, so the compliance presses lightly [m]."""
TOUCHDOWN_SPEED = 0.1
"""Speed of a touchdown's moves [m/s] (each lasts at least MIN_MOVE)."""
MIN_MOVE = 1.0
"""Shortest touchdown move [s]."""
TOUCHDOWN_GRACE = 2.0
"""A touchdown that has not touched this long after its moves is given up [s]."""
AUTO_PERIOD = 250
"""Ticks between two looks of the automatic contact choice (4 Hz at 1 kHz)."""
AUTO_HYSTERESIS = 0.25
"""A configuration is chosen automatically only if its optimal H is below
(1 − this) × the active one's."""
AUTO_DWELL = 1.0
"""... and has been for this long [s] (a passing push does not switch)."""
AUTO_REST = 2.0
"""No automatic switch within this long after a switch or touchdown ended [s]."""


def carries_load(model: mujoco.MjModel, geom: int) -> bool:
    """Whether the robot may balance on ``geom``: the rule for supports.

    A support must push back whatever the robot asks within its friction cone,
    which only a surface fixed to the world does: the floor, a fixed wall or
    table (geoms of bodies welded to the world body, no joint in between). A free
    object never is — a table that slides under the push, a box that is carried or
    held by a person (a weld constraint, not a fixed body): what it pushes back
    depends on its own motion, which the GIWC (eq. 8) does not model.
    """
    return int(model.body_weldid[model.geom_bodyid[geom]]) == 0


def load_bearing_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Per geom of ``model``: :func:`carries_load`."""
    return np.array([carries_load(model, g) for g in range(model.ngeom)], dtype=bool)


@dataclass
class _Spot:
    """Where an end-effector left its support: its frame then, and the surface's
    normal (into the robot)."""

    position: FloatArray
    rotation: FloatArray
    normal: FloatArray


@dataclass
class _Touchdown:
    """A requested switch whose end-effectors are first put back down."""

    target: tuple[str, ...]
    names: tuple[str, ...]
    phase: str
    """``over`` (to CLEARANCE off the spot), ``down`` (onto it), ``wait``."""
    deadline: float
    """Simulated time after which it is given up [s]."""


class ContactTracker:
    """Contact detection, candidate configurations and switch requests.

    ``robot_geom``: per MuJoCo geom, whether it belongs to the robot;
    ``ee_of_geom``: geom id -> the end-effector whose link subtree holds it;
    ``load_bearing``: per geom, :func:`carries_load` (None: every geom does);
    ``moves``: the end-effector moves a touchdown uses.
    """

    def __init__(
        self,
        data: mujoco.MjData,
        controller: BalanceController,
        robot_geom: np.ndarray,
        ee_of_geom: dict[int, str],
        load_bearing: np.ndarray | None = None,
        moves: EndEffectorMoves | None = None,
    ) -> None:
        self.data = data
        self.ctrl = controller
        self._robot_geom = robot_geom
        self._ee_of_geom = ee_of_geom
        self._load_bearing = (
            load_bearing
            if load_bearing is not None
            else np.ones(len(robot_geom), dtype=bool)
        )
        self._moves = moves
        self._cache: tuple[int, tuple[str, ...], tuple[str, ...]] = (-1, (), ())
        self._candidate_key: tuple | None = None
        self._spots: dict[str, _Spot] = {}
        self._previous: tuple[str, ...] | None = None
        """The configuration before the last switch (its way back)."""
        self._touchdown: _Touchdown | None = None
        self.last_refusal: str | None = None
        """Why the last touchdown was given up, or None."""
        self.auto = False
        """The automatic contact choice is on (module docstring)."""
        self.auto_reason: str | None = None
        """Why the last automatic switch started (None: none yet)."""
        self._auto_since: tuple[tuple[str, ...], float] | None = None
        self._busy_until = -math.inf

    def reset(self) -> None:
        self._cache = (-1, (), ())
        self._candidate_key = None
        self._spots = {}
        self._previous = None
        self._touchdown = None
        self.last_refusal = None
        self.auto_reason = None
        self._auto_since = None
        self._busy_until = -math.inf

    # --- contacts ---------------------------------------------------------------
    def _scan(self, step: int) -> None:
        if self._cache[0] == step:
            return
        d = self.data
        touching: set[str] = set()
        sums: dict[str, list[float]] = {}  # supported end-effector -> Σ normals
        # the contacts' arrays at once, the arithmetic in floats (a struct
        # d.contact[i] per contact and numpy on 3-vectors: 31 µs a scan on two
        # feet, ≈ 12 µs so)
        contact = d.contact
        pairs, frames = contact.geom, contact.frame
        robot_geom, ee_of_geom = self._robot_geom, self._ee_of_geom
        robot = robot_geom[pairs]
        for i in np.flatnonzero(robot[:, 0] != robot[:, 1]).tolist():
            g1, g2 = pairs[i].tolist()
            # the robot's geom and the other one; MuJoCo's normal points from
            # geom 1 to geom 2: flipped so it points from the environment into
            # the robot
            mine, other, sign = (g1, g2, -1.0) if robot_geom[g1] else (g2, g1, 1.0)
            ee = ee_of_geom.get(mine)
            if ee is None:
                continue
            touching.add(ee)
            if not self._load_bearing[other]:
                continue  # a free object: touched, never a support
            nx, ny, nz = frames[i, :3].tolist()
            total = sums.get(ee)
            if total is None:
                sums[ee] = [sign * nx, sign * ny, sign * nz]
            else:
                total[0] += sign * nx
                total[1] += sign * ny
                total[2] += sign * nz
        normals = {}
        for ee, (nx, ny, nz) in sums.items():
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if norm > 0:
                normals[ee] = np.array((nx / norm, ny / norm, nz / norm))
        self.ctrl.surface_normals = normals
        supported = sums.keys()
        order = tuple(n for n in self.ctrl.ee if n in touching)
        on_support = tuple(n for n in self.ctrl.ee if n in supported)
        self._cache = (step, order, on_support)

    def in_contact(self, step: int) -> tuple[str, ...]:
        """End-effectors whose links touch something that is not the robot (and
        the controller's surface normals of each support), once per ``step``."""
        self._scan(step)
        return self._cache[1]

    def supported(self, step: int) -> tuple[str, ...]:
        """End-effectors on a surface that can carry load (:func:`carries_load`)."""
        self._scan(step)
        return self._cache[2]

    def _put_back(self, step: int) -> tuple[str, ...]:
        """End-effectors off their support that a switch may put back on its spot."""
        on = set(self.supported(step)) | set(self.ctrl.balancing)
        return tuple(
            n for n in self._spots if n not in on and n in self.ctrl.interacting
        )

    # --- candidates ---------------------------------------------------------------
    def refresh_candidates(self, step: int) -> None:
        """Potentials of every configuration of supported end-effectors (those
        off their support at their spot) with at least one foot."""
        ctrl = self.ctrl
        back = self._put_back(step)
        on = set(self.supported(step)) | set(ctrl.balancing)
        key = (tuple(sorted(on)), back)
        if key == self._candidate_key:
            return
        self._candidate_key = key
        frames = {n: (self._spots[n].position, self._spots[n].rotation) for n in back}
        normals = {n: self._spots[n].normal for n in back}
        candidates: dict[tuple[str, ...], Any] = {}
        names = [n for n in ctrl.ee if n in on or n in back]
        for r in range(1, len(names) + 1):
            for combo in itertools.combinations(names, r):
                if not any(ctrl.ee[n].kind == "foot" for n in combo):
                    continue
                try:
                    contacts = ctrl.make_contacts(combo, frames, normals)
                    candidates[combo] = ctrl.potential_of(contacts)
                except BalanceLabError:
                    continue
        ctrl.candidates = candidates

    def contact_state(self, step: int, com_xy: FloatArray) -> ContactState:
        """What GET /api/contacts reports (run in the simulation thread): the
        active configuration and the few offered ones (module docstring)."""
        ctrl = self.ctrl
        in_contact = self.in_contact(step)
        self.refresh_candidates(step)
        back = set(self._put_back(step))
        w_int = (
            ctrl.potential.interaction_wrench_at_origin
            if ctrl.potential
            else np.zeros(6)
        )
        active: list[Candidate] = []
        offered: list[Candidate] = []
        for combo, cand in ctrl.candidates.items():
            cand.update_interaction_wrench_at_origin(w_int)
            optimum = cand.argmin(com_xy)
            best = optimum.com_xy
            is_active = set(combo) == set(ctrl.balancing)
            if not is_active and (
                not optimum.feasible or not math.isfinite(optimum.potential)
            ):
                continue  # a support it cannot balance on: not offered
            reason = self._unreachable(combo)
            entry = Candidate(
                tuple(combo),
                reason is None,
                reason,
                float(cand.evaluate(com_xy).value),
                (float(best[0]), float(best[1])) if best is not None else None,
                float(optimum.potential) if math.isfinite(optimum.potential) else None,
                tuple(n for n in combo if n in back),
            )
            (active if is_active else offered).append(entry)
        return ContactState(
            tuple(in_contact),
            tuple(ctrl.balancing),
            tuple(ctrl.interacting),
            ctrl.switch.diagnostics() if ctrl.switch is not None else None,
            tuple(active + self._shortlist(offered)),
            self._touchdown.names if self._touchdown is not None else (),
            self.auto,
            self.auto_reason,
        )

    def _shortlist(self, offered: list[Candidate]) -> list[Candidate]:
        """The way back of the last switch and the way home (on all feet), then
        the best others by optimal H."""
        offered.sort(key=lambda c: c.optimal_potential or math.inf)
        feet = {n for n, e in self.ctrl.ee.items() if e.kind == "foot"}
        wanted = [feet] if self._previous is None else [set(self._previous), feet]
        first = [c for key in wanted for c in offered if set(c.configuration) == key]
        first = list(dict.fromkeys(first))
        rest = [c for c in offered if c not in first]
        return first + rest[: MAX_OFFERED - len(first)]

    def _unreachable(self, combo: tuple[str, ...]) -> str | None:
        """Why ``combo`` cannot be switched to now, or None."""
        ctrl = self.ctrl
        if set(combo) == set(ctrl.balancing):
            return "active configuration"
        if self._touchdown is not None:
            names = ", ".join(self._touchdown.names)
            return f"putting {names} back down first"
        if ctrl.switch is not None:
            return "a switch is in progress"
        return None

    # --- switching -------------------------------------------------------------------
    def start_switch(
        self, configuration: Sequence[str], step: int, dt: float
    ) -> dict[str, Any]:
        """Validate and start Algorithm 1 towards ``configuration`` — after putting
        back down, where they left their support, the end-effectors it needs that
        are off it (then the answer says ``touchdown``)."""
        ctrl = self.ctrl
        target = tuple(configuration)
        unknown = sorted(set(target) - set(ctrl.ee))
        if unknown:
            raise CommandError(
                f"Unknown end-effector(s) {unknown}; valid: {', '.join(ctrl.ee)}"
            )
        if not target or len(set(target)) != len(target):
            raise CommandError(
                "configuration must list distinct end-effectors, at least one"
            )
        if not any(ctrl.ee[n].kind == "foot" for n in target):
            raise CommandError("configuration needs at least one foot")
        if self._touchdown is not None:
            raise CommandError(
                f"Putting {', '.join(self._touchdown.names)} back down for a switch "
                f"to {list(self._touchdown.target)}: wait until it is done"
            )
        in_contact = self.in_contact(step)
        on = set(self.supported(step)) | set(ctrl.balancing)
        back = set(self._put_back(step))
        missing = [n for n in target if n not in on and n not in back]
        if missing:
            free = [n for n in missing if n in in_contact]
            if free == missing:
                raise CommandError(
                    f"Not a support: {', '.join(free)} touches only a free object, "
                    "which cannot carry load (supports: the floor and fixed walls "
                    "or tables)"
                )
            raise CommandError(
                f"Not in contact now: {', '.join(missing)} "
                f"(in contact: {', '.join(in_contact) or 'none'})"
            )
        order = tuple(n for n in ctrl.ee if n in target)
        down = tuple(n for n in order if n in back)
        if down:
            return self._start_touchdown(order, down, step)
        return self._begin(order, dt, step)

    def _begin(self, order: tuple[str, ...], dt: float, step: int) -> dict[str, Any]:
        ctrl = self.ctrl
        source = ctrl.balancing
        contacts = ctrl.make_contacts(order)
        potential = ctrl.potential_of(contacts)
        leaving = {c.name: c for c in ctrl.contacts if c.name not in order}
        ctrl.start_switch(order, potential, contacts, dt)
        for name, contact in leaving.items():
            self._spots[name] = _Spot(
                ctrl.dyn.frame_position(name).copy(),
                ctrl.dyn.frame_rotation(name).copy(),
                contact.rotation[:, 2].copy(),
            )
        for name in order:
            self._spots.pop(name, None)
        self._previous = tuple(source)
        self._candidate_key = None
        self.refresh_candidates(step)  # the H plot follows the new stance at once
        return ctrl.switch.as_json() if ctrl.switch is not None else {}

    def _start_touchdown(
        self, order: tuple[str, ...], down: tuple[str, ...], step: int
    ) -> dict[str, Any]:
        """Check the target balances with ``down`` at their spots, then move them."""
        ctrl = self.ctrl
        if ctrl.switch is not None:
            raise CommandError(
                f"A switch to {list(ctrl.switch.target)} is in progress "
                f"(phase {ctrl.switch.phase})"
            )
        if self._moves is None:
            raise CommandError("This simulation cannot move end-effectors back down")
        frames = {n: (self._spots[n].position, self._spots[n].rotation) for n in down}
        normals = {n: self._spots[n].normal for n in down}
        potential = ctrl.potential_of(ctrl.make_contacts(order, frames, normals))
        if ctrl.potential is not None:
            potential.update_interaction_wrench_at_origin(
                ctrl.potential.interaction_wrench_at_origin
            )
        if not potential.argmin(ctrl.dyn.com[:2].copy()).feasible:
            raise CommandError(
                f"No CoM position balances the robot on {list(order)} under the "
                "current interaction forces"
            )
        now = float(self.data.time)
        longest = 0.0
        for name in down:
            spot = self._spots[name]
            over = spot.position + CLEARANCE * spot.normal
            duration = self._move_time(ctrl.dyn.frame_position(name), over)
            self._moves.move(name, over, duration, now)
            ctrl.ee[name].target_rotation = spot.rotation.copy()
            longest = max(longest, duration)
        self._touchdown = _Touchdown(
            order, down, "over", now + longest + 2 * MIN_MOVE + TOUCHDOWN_GRACE
        )
        self.last_refusal = None
        log.info("Putting %s back down before switching to %s", down, list(order))
        return {"touchdown": list(down), "target": list(order)}

    @staticmethod
    def _move_time(start: FloatArray, goal: FloatArray) -> float:
        return max(MIN_MOVE, float(np.linalg.norm(goal - start)) / TOUCHDOWN_SPEED)

    def auto_choose(self, step: int, dt: float) -> None:
        """The automatic contact choice's look (module docstring), every
        :data:`AUTO_PERIOD` ticks when :attr:`auto` is on."""
        if not self.auto or step % AUTO_PERIOD:
            return
        ctrl = self.ctrl
        now = float(self.data.time)
        if ctrl.switch is not None or self._touchdown is not None:
            self._auto_since = None
            self._busy_until = now + AUTO_REST
            return
        if now < self._busy_until or ctrl.potential is None:
            return
        self.refresh_candidates(step)
        on = set(self.supported(step)) | set(ctrl.balancing)
        feet = {n for n in ctrl.balancing if ctrl.ee[n].kind == "foot"}
        com_xy = ctrl.dyn.com[:2].copy()
        w_int = ctrl.potential.interaction_wrench_at_origin
        current = math.inf
        best: tuple[float, tuple[str, ...]] | None = None
        for combo, cand in ctrl.candidates.items():
            if not (feet <= set(combo) <= on):
                continue
            cand.update_interaction_wrench_at_origin(w_int)
            optimum = cand.argmin(com_xy)
            value = optimum.potential if optimum.feasible else math.inf
            if set(combo) == set(ctrl.balancing):
                current = value
            elif math.isfinite(value) and (best is None or value < best[0]):
                best = (value, combo)
        if best is None or not best[0] < (1.0 - AUTO_HYSTERESIS) * current:
            self._auto_since = None
            return
        value, combo = best
        if self._auto_since is None or self._auto_since[0] != combo:
            self._auto_since = (combo, now)
            return
        if now - self._auto_since[1] < AUTO_DWELL:
            return
        source = "+".join(ctrl.balancing)
        reason = (
            f"t = {now:.1f} s: optimal H of {'+'.join(combo)} {value:.3g} < "
            f"{1.0 - AUTO_HYSTERESIS:.2f} × {current:.3g} of {source} for "
            f"{AUTO_DWELL:g} s"
        )
        self._auto_since = None
        try:
            self._begin(tuple(n for n in ctrl.ee if n in combo), dt, step)
        except BalanceLabError as exc:  # refused (e.g. infeasible): try later
            self._busy_until = now + AUTO_REST
            log.info("Automatic contact choice refused: %s", exc)
            return
        self.auto_reason = reason
        log.info("Automatic contact choice: %s", reason)

    def advance(self, step: int, dt: float) -> None:
        """A touchdown's next move, and its switch once every end-effector touches
        its support (called every tick; nothing to do without a touchdown); the
        automatic contact choice's look when it is due."""
        self.auto_choose(step, dt)
        job = self._touchdown
        if job is None or self._moves is None:
            return
        moving = set(self._moves.moving) & set(job.names)
        now = float(self.data.time)
        if job.phase == "over" and not moving:
            for name in job.names:
                spot = self._spots[name]
                goal = spot.position - PRESS * spot.normal
                self._moves.move(name, goal, MIN_MOVE, now)
            job.phase = "down"
            return
        if job.phase == "down" and step % 10 == 0:
            if set(job.names) <= set(self.supported(step)):
                job.phase = "wait"
            elif now > job.deadline:
                self._give_up(f"{', '.join(job.names)} did not reach the support")
            return
        if job.phase == "wait" and not moving:
            self._touchdown = None
            try:
                self._begin(job.target, dt, step)
            except BalanceLabError as exc:
                self._give_up(str(exc))

    def _give_up(self, why: str) -> None:
        self._touchdown = None
        self.last_refusal = why
        log.warning("Touchdown given up: %s", why)
