"""Which end-effectors touch the world, and the contact switches that allows.

Part of :class:`server.sim.loop.Simulation` (a mixin: the methods run in the
simulation thread on its MuJoCo data and controller). Contacts are read from
MuJoCo's contact list with their normals, which the controller uses to orient new
contact frames; every configuration of in-contact end-effectors with at least one
foot is a candidate whose GIWC potential is kept for display (Fig. 8) and for
``POST /api/contacts/switch`` (Algorithm 1).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.core.errors import BalanceLabError, CommandError
from server.core.types import FloatArray


class ContactStateMixin:
    """Contact detection, candidate configurations and switch requests."""

    def end_effectors_in_contact(self) -> tuple[str, ...]:
        """End-effectors whose links touch something that is not the robot."""
        if self._in_contact_cache[0] == self.step_count:
            return self._in_contact_cache[1]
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
        self.balance_controller.surface_normals = {
            n: v / np.linalg.norm(v)
            for n, v in normals.items()
            if np.linalg.norm(v) > 0
        }
        order = tuple(n for n in self.balance_controller.ee if n in touching)
        self._in_contact_cache = (self.step_count, order)
        return order

    def refresh_candidates(self) -> None:
        """Potentials of every configuration the in-contact end-effectors allow."""
        in_contact = self.end_effectors_in_contact()
        ctrl = self.balance_controller
        key = tuple(sorted(set(in_contact) | set(ctrl.balancing)))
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

    def contact_state(self) -> dict[str, Any]:
        """What GET /api/contacts reports (run in the simulation thread)."""
        ctrl = self.balance_controller
        in_contact = self.end_effectors_in_contact()
        self.refresh_candidates()
        w_int = (
            ctrl.potential.interaction_wrench_at_origin
            if ctrl.potential
            else np.zeros(6)
        )
        com_xy = self.dynamics.com[:2].copy()
        reachable = []
        for combo, cand in ctrl.candidates.items():
            entry: dict[str, Any] = {"configuration": list(combo)}
            missing = [
                n for n in combo if n not in in_contact and n not in ctrl.balancing
            ]
            cand.update_interaction_wrench_at_origin(w_int)
            optimum = cand.argmin(com_xy)
            if set(combo) == set(ctrl.balancing):
                entry.update(reachable=False, reason="active configuration")
            elif missing:
                entry.update(
                    reachable=False, reason=f"not in contact: {', '.join(missing)}"
                )
            elif not optimum.feasible:
                entry.update(
                    reachable=False, reason="no feasible CoM under the current forces"
                )
            elif ctrl.switch is not None:
                entry.update(reachable=False, reason="a switch is in progress")
            else:
                entry.update(reachable=True, reason=None)
            entry["potential"] = cand.evaluate(com_xy).value
            entry["optimal_com_xy"] = (
                optimum.com_xy.tolist() if optimum.com_xy is not None else None
            )
            reachable.append(entry)
        return {
            "in_contact": list(in_contact),
            "active": list(ctrl.balancing),
            "interacting": list(ctrl.interacting),
            "switch": ctrl.switch.as_json() if ctrl.switch is not None else None,
            "configurations": reachable,
        }

    def start_contact_switch(self, configuration: Sequence[str]) -> dict[str, Any]:
        """Validate and start Algorithm 1 towards ``configuration``."""
        ctrl = self.balance_controller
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
        in_contact = self.end_effectors_in_contact()
        missing = [n for n in target if n not in in_contact]
        if missing:
            raise CommandError(
                f"Not in contact now: {', '.join(missing)} "
                f"(in contact: {', '.join(in_contact) or 'none'})"
            )
        order = tuple(n for n in ctrl.ee if n in target)
        contacts = ctrl.make_contacts(order)
        potential = ctrl.potential_of(contacts)
        ctrl.start_switch(order, potential, contacts, self.dt)
        self.refresh_candidates()
        return ctrl.switch.as_json() if ctrl.switch is not None else {}
