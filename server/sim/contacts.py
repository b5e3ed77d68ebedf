"""Which end-effectors touch the world, and the contact switches that allows.

Contacts are read from MuJoCo's contact list with their normals, which the
controller uses to orient new contact frames; every configuration of in-contact
end-effectors with at least one foot is a candidate whose GIWC potential is kept
for display (Fig. 8) and for ``POST /api/contacts/switch`` (Algorithm 1).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from server.control.balance_controller import BalanceController
from server.core.errors import BalanceLabError, CommandError
from server.core.types import FloatArray
from server.sim.values import Candidate, ContactState


class ContactTracker:
    """Contact detection, candidate configurations and switch requests.

    ``robot_geom``: per MuJoCo geom, whether it belongs to the robot;
    ``ee_of_geom``: geom id -> the end-effector whose link subtree holds it.
    """

    def __init__(
        self,
        data: mujoco.MjData,
        controller: BalanceController,
        robot_geom: np.ndarray,
        ee_of_geom: dict[int, str],
    ) -> None:
        self.data = data
        self.ctrl = controller
        self._robot_geom = robot_geom
        self._ee_of_geom = ee_of_geom
        self._cache: tuple[int, tuple[str, ...]] = (-1, ())
        self._candidate_key: tuple[str, ...] | None = None

    def reset(self) -> None:
        self._cache = (-1, ())
        self._candidate_key = None

    def in_contact(self, step: int) -> tuple[str, ...]:
        """End-effectors whose links touch something that is not the robot (and
        the controller's surface normals of each), computed once per ``step``."""
        if self._cache[0] == step:
            return self._cache[1]
        d = self.data
        touching = set()
        normals: dict[str, FloatArray] = {}
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = con.geom[0], con.geom[1]
            for mine, other, sign in ((g1, g2, -1.0), (g2, g1, 1.0)):
                if self._robot_geom[mine] and not self._robot_geom[other]:
                    ee = self._ee_of_geom.get(int(mine))
                    if ee is not None:
                        touching.add(ee)
                        # MuJoCo's normal points from geom 1 to geom 2: flip it so
                        # it points from the environment into the robot.
                        normals[ee] = (
                            normals.get(ee, np.zeros(3)) + sign * con.frame[:3]
                        )
        self.ctrl.surface_normals = {
            n: v / np.linalg.norm(v)
            for n, v in normals.items()
            if np.linalg.norm(v) > 0
        }
        order = tuple(n for n in self.ctrl.ee if n in touching)
        self._cache = (step, order)
        return order

    def refresh_candidates(self, step: int) -> None:
        """Potentials of every configuration the in-contact end-effectors allow."""
        ctrl = self.ctrl
        key = tuple(sorted(set(self.in_contact(step)) | set(ctrl.balancing)))
        if key == self._candidate_key:
            return
        self._candidate_key = key
        candidates: dict[tuple[str, ...], Any] = {}
        names = [n for n in ctrl.ee if n in key]
        for r in range(1, len(names) + 1):
            for combo in itertools.combinations(names, r):
                if not any(ctrl.ee[n].kind == "foot" for n in combo):
                    continue
                try:
                    candidates[combo] = ctrl.potential_of(ctrl.make_contacts(combo))
                except BalanceLabError:
                    continue
        ctrl.candidates = candidates

    def contact_state(self, step: int, com_xy: FloatArray) -> ContactState:
        """What GET /api/contacts reports (run in the simulation thread)."""
        ctrl = self.ctrl
        in_contact = self.in_contact(step)
        self.refresh_candidates(step)
        w_int = (
            ctrl.potential.interaction_wrench_at_origin
            if ctrl.potential
            else np.zeros(6)
        )
        entries = []
        for combo, cand in ctrl.candidates.items():
            cand.update_interaction_wrench_at_origin(w_int)
            optimum = cand.argmin(com_xy)
            reason = self._unreachable(combo, in_contact, optimum.feasible)
            best = optimum.com_xy
            entries.append(
                Candidate(
                    tuple(combo),
                    reason is None,
                    reason,
                    float(cand.evaluate(com_xy).value),
                    (float(best[0]), float(best[1])) if best is not None else None,
                )
            )
        return ContactState(
            tuple(in_contact),
            tuple(ctrl.balancing),
            tuple(ctrl.interacting),
            ctrl.switch.diagnostics() if ctrl.switch is not None else None,
            tuple(entries),
        )

    def _unreachable(
        self, combo: tuple[str, ...], in_contact: Sequence[str], feasible: bool
    ) -> str | None:
        """Why ``combo`` cannot be switched to now, or None."""
        ctrl = self.ctrl
        missing = [n for n in combo if n not in in_contact and n not in ctrl.balancing]
        if set(combo) == set(ctrl.balancing):
            return "active configuration"
        if missing:
            return f"not in contact: {', '.join(missing)}"
        if not feasible:
            return "no feasible CoM under the current forces"
        if ctrl.switch is not None:
            return "a switch is in progress"
        return None

    def start_switch(
        self, configuration: Sequence[str], step: int, dt: float
    ) -> dict[str, Any]:
        """Validate and start Algorithm 1 towards ``configuration``."""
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
        in_contact = self.in_contact(step)
        missing = [n for n in target if n not in in_contact]
        if missing:
            raise CommandError(
                f"Not in contact now: {', '.join(missing)} "
                f"(in contact: {', '.join(in_contact) or 'none'})"
            )
        order = tuple(n for n in ctrl.ee if n in target)
        contacts = ctrl.make_contacts(order)
        potential = ctrl.potential_of(contacts)
        ctrl.start_switch(order, potential, contacts, dt)
        self.refresh_candidates(step)
        return ctrl.switch.as_json() if ctrl.switch is not None else {}
