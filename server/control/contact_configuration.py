"""The controller's contact configuration: which end-effectors balance, their
contact models and GIWC potential, the QP set up for them, and Algorithm 1's
switches from one configuration to another.

:class:`ContactConfiguration` holds that state and the requests that change it
(called from the simulation thread between ticks); every refused request raises
:class:`ControlError` and changes nothing. :class:`BalanceController
<server.control.balance_controller.BalanceController>` adds the tick on top.

Gains: in ``giwc`` mode the gradient gain is k_b = K_xy / λ_max(∇²H) at the
optimum of H for the current contacts, so that near its optimum the GIWC law is as
stiff as the ``com_compliance`` spring K_xy — the two modes compare at the same CoM
stiffness; what differs is where they pull the CoM to.

**Actuation-aware sets (beyond the paper, off by default).** With
:attr:`ContactConfiguration.actuation_aware`, every balancing contact's set is
intersected with its limb's actuation wrench set (server/stability/actuation.py,
eq. A2) at the current posture. The QP (eq. 4–6) then carries the limbs' torque
limits as rows, exactly; the fast GIWC caps each point contact (a hand) at its
arm's normal-force cap instead of the fixed 60 N. A sole keeps its cone in the
GIWC — its leg's set along the cone's extreme rays (full friction at a corner)
is only a few hundred newtons on TALOS while straight down it is kilonewtons, so a
uniform cap would leave two feet unable to carry the robot, and the exact sum of
two legs' sets (≈300 vertices each) is out of reach of the polyhedral routes; the
QP and the feasible region (an LP, exact) hold the legs to their limits instead.
The posture changes the sets: :meth:`ContactConfiguration.refresh_actuation`
recomputes them every :data:`ACTUATION_REFRESH_PERIOD` ticks (a few µs) and
rebuilds the GIWC and the QP only when a cap or a row moved by more than
:data:`ACTUATION_TOLERANCE`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from server.control.com_law import gradient_gain, optimum_curvature
from server.control.config import BalanceGains, EndEffector, Mode, checked_mode
from server.control.contact_switching import ContactSwitch, plan_switch
from server.control.interaction_compliance import InteractionCompliances
from server.control.stance import contact_models, limb_actuation, stance_potential
from server.control.wrench_qp import ContactConstraint, WrenchDistributionQP
from server.core.errors import ControlError
from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics
from server.stability.actuation import LimbActuation
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact
from server.stability.wrenches import move_moment_point

log = logging.getLogger(__name__)

ACTUATION_REFRESH_PERIOD = 250
"""Ticks between two recomputations of the actuation-aware sets (4 Hz at 1 kHz)."""
ACTUATION_TOLERANCE = 0.02
"""Relative change of a limb's rows (or cap) above which the GIWC and the QP are
rebuilt with the new sets."""


class ContactConfiguration:
    """Balancing and interacting end-effectors, their contacts, H and the QP."""

    def __init__(
        self,
        dynamics: RobotDynamics,
        end_effectors: Sequence[EndEffector],
        mode: Mode = "giwc",
        gains: BalanceGains | None = None,
    ) -> None:
        self.dyn = dynamics
        self.ee = {e.name: e for e in end_effectors}
        self.mode: Mode = mode
        self.gains = gains if gains is not None else BalanceGains()
        self.mass = dynamics.mass
        self.gravity = dynamics.gravity_acceleration
        """g [m/s²] of the robot model: gravity is (0, 0, −g)."""
        self.weight = self.mass * self.gravity
        """m g [N]."""
        self.qp = WrenchDistributionQP()
        self.balancing: tuple[str, ...] = ()
        self._interacting: tuple[str, ...] = ()
        self._int_rows: tuple[int, ...] = ()
        """Blocks of the interacting end-effectors in the dynamics' arrays."""
        self.compliances = InteractionCompliances(len(self.ee))
        self.contacts: tuple[Contact, ...] = ()
        self.potential: BalancePotential | None = None
        self.k_b = 0.0
        """Gradient gain k_b of eq. (15) [N²·m]."""
        self._curvature: tuple[BalancePotential, float] | None = None
        """(potential, its :func:`optimum_curvature`): a new CoM stiffness costs a
        division, not an argmin (a script setting it 200 times a second had
        halved the simulation's speed)."""
        self.switch: ContactSwitch | None = None
        """The running switch (Algorithm 1), or None."""
        self._switch_union: tuple[str, ...] = ()
        """While switching: the QP's contacts, both configurations'."""
        self._switch_joining = np.zeros(0, dtype=bool)
        """While switching: which of them join (are in the target only)."""
        self._switch_target: tuple[list[Contact], BalancePotential] | None = None
        """While switching: the target's contacts and potential."""
        self.surface_normals: dict[str, FloatArray] = {}
        """End-effector -> measured contact normal into the robot (from MuJoCo)."""
        self.candidates: dict[tuple[str, ...], BalancePotential] = {}
        """Potentials of candidate configurations (for display and switching)."""
        self.actuation_aware = False
        """Contact sets include the limbs' actuation sets (module docstring)."""
        self.limb_joints: dict[str, np.ndarray] = {}
        """End-effector -> indices (into τ) of its own limb's joints (set by the
        controller)."""
        self.effort_limits = np.zeros(0)
        """(n,) joint effort limits [N·m] (set by the controller)."""
        self.joint_names: tuple[str, ...] = ()
        self.actuation_rebuilds = 0
        """How many times the refresh rebuilt the GIWC and QP (diagnostics)."""

    # --- configuration (called from the simulation thread) ---------------------
    @property
    def interacting(self) -> tuple[str, ...]:
        """End-effectors under an interaction compliance (not balancing)."""
        return self._interacting

    @interacting.setter
    def interacting(self, names: Sequence[str]) -> None:
        self._interacting = tuple(names)
        self._int_rows = tuple(self.dyn.index[n] for n in self._interacting)
        # a limb that stops interacting forgets its F/T filter and its yield
        for store in (self.compliances.filtered, self.compliances.offsets):
            for name in [n for n in store if n not in self._interacting]:
                del store[name]

    def make_contacts(
        self,
        names: Sequence[str],
        frames: dict[str, tuple[FloatArray, FloatArray]] | None = None,
        normals: dict[str, FloatArray] | None = None,
    ) -> list[Contact]:
        """Contact models (eq. 6) of end-effectors at their current frame poses, or
        at ``frames`` (position, rotation) with surface ``normals`` for those they
        name (an end-effector to be put back where it left its support)."""
        return contact_models(
            names,
            self.dyn,
            self.ee,
            self.surface_normals | (normals or {}),
            frames,
            self.limb_actuations(names) if self.actuation_aware else None,
        )

    def limb_actuations(self, names: Sequence[str]) -> dict[str, LimbActuation]:
        """Each end-effector's limb at the current posture (eq. A1)."""
        return {
            n: limb_actuation(
                self.dyn, n, self.limb_joints[n], self.effort_limits, self.joint_names
            )
            for n in names
        }

    def set_actuation_aware(self, on: bool) -> None:
        """Turn the actuation-aware sets on or off; rebuilds the stance now.

        Refused while a switch runs, and (changing nothing) when the new sets
        leave no feasible stance (a limb that cannot hold its minimum force).
        """
        on = bool(on)
        if on == self.actuation_aware:
            return
        if self.switch is not None:
            raise ControlError("Cannot change the contact sets while a switch runs")
        self.actuation_aware = on
        try:
            if self.balancing:
                self.set_contact_configuration(self.balancing, self.interacting)
        except Exception:
            self.actuation_aware = not on
            raise

    def refresh_actuation(self) -> bool:
        """Recompute the balancing contacts' actuation sets at the current posture
        (same contact poses); rebuild the GIWC and QP if they moved by more than
        :data:`ACTUATION_TOLERANCE`. True when rebuilt."""
        if not self.actuation_aware or self.switch is not None or not self.contacts:
            return False
        frames = {c.name: (c.position, c.rotation) for c in self.contacts}
        contacts = self.make_contacts(self.balancing, frames)
        if not any(
            _moved(old, new) for old, new in zip(self.contacts, contacts, strict=True)
        ):
            return False
        potential = self.potential_of(contacts)
        potential.update_interaction_wrench_at_origin(
            self.potential.interaction_wrench_at_origin
            if self.potential is not None
            else np.zeros(6)
        )
        self.qp.set_contacts([_qp_constraint(c) for c in contacts])
        self.contacts = tuple(contacts)
        self.potential = potential
        self.k_b = self._gradient_gain(potential, self.gains.com_stiffness_xy)
        self.actuation_rebuilds += 1
        return True

    def normal_force_caps(self) -> dict[str, float | None]:
        """Each balancing contact's normal-force bound in the GIWC [N] (None:
        unbounded): the hand's derived cap when actuation-aware."""
        return {c.name: c.giwc_max_normal_force for c in self.contacts}

    def potential_of(self, contacts: Sequence[Contact]) -> BalancePotential:
        """H (eq. 13) on the GIWC (eq. 8) of these contacts, in the stance's heading."""
        feet = [n for n, e in self.ee.items() if e.kind == "foot"]
        return stance_potential(contacts, feet, self.mass, self.gravity)

    def set_contact_configuration(
        self,
        balancing: Sequence[str],
        interacting: Sequence[str],
        prepared: tuple[list[Contact], BalancePotential] | None = None,
    ) -> None:
        """New balancing set: contacts at the current frame poses, GIWC, QP setup."""
        unknown = sorted((set(balancing) | set(interacting)) - set(self.ee))
        if unknown:
            raise ControlError(
                f"Unknown end-effector(s) {unknown}; valid: {', '.join(self.ee)}"
            )
        if not balancing:
            raise ControlError("At least one balancing end-effector is needed")
        if prepared is None:
            contacts = self.make_contacts(balancing)
            potential = self.potential_of(contacts)
        else:
            contacts, potential = prepared
        k_b = self._gradient_gain(potential, self.gains.com_stiffness_xy)
        self.qp.set_contacts([_qp_constraint(c) for c in contacts])
        self.balancing = tuple(balancing)
        self.interacting = tuple(n for n in interacting if n not in balancing)
        self.contacts = tuple(contacts)
        self.potential = potential
        self.k_b = k_b
        self.switch = None
        log.info(
            "Contact configuration %s (%d GIWC faces), interaction %s",
            self.balancing,
            potential.giwc.A.shape[0],
            self.interacting,
        )

    def start_switch(
        self,
        target: Sequence[str],
        target_potential: BalancePotential,
        target_contacts: Sequence[Contact],
        dt: float,
    ) -> ContactSwitch:
        """Begin Algorithm 1 from the current balancing set to ``target``.

        Raises ControlError (and changes nothing) if a switch is running or the
        target configuration has no feasible CoM under the current interaction.
        """
        if self.switch is not None:
            raise ControlError(
                f"A switch to {list(self.switch.target)} is in progress "
                f"(phase {self.switch.phase})"
            )
        target = tuple(target)
        if set(target) == set(self.balancing):
            raise ControlError(f"Already balancing on {list(self.balancing)}")
        potential = self.potential
        assert potential is not None
        saved = potential.interaction_wrench_at_origin
        # The interaction wrenches that remain once joining end-effectors balance:
        # their compliance wrenches leave w_int (they become part of w_bal).
        w_int = saved.copy()
        origin = np.zeros(3)
        for j, name in enumerate(self.interacting):
            if name in target:
                f = self.compliances.wrenches[j]
                w_int -= move_moment_point(f, self.dyn.frame_position(name), origin)
        try:
            switch = plan_switch(
                *(self.balancing, target, potential, target_potential),
                *(w_int, self.dyn.com[:2].copy(), self.weight, dt),
            )
        except ControlError:
            potential.update_interaction_wrench_at_origin(saved)
            raise
        union = switch.union
        union_contacts = {c.name: c for c in (*self.contacts, *target_contacts)}
        self.qp.set_contacts([_qp_constraint(union_contacts[n]) for n in union])
        self._switch_joining = np.array([n not in self.balancing for n in union])
        self.qp.set_shares(
            np.array([switch.contact_shares()[n] for n in union]), self._switch_joining
        )
        self._switch_target = (list(target_contacts), target_potential)
        self._switch_union = union
        # a joining end-effector stops being an interaction compliance: it balances
        self.interacting = tuple(n for n in self.interacting if n not in union)
        self.switch = switch
        log.info("Contact switch %s -> %s started", list(self.balancing), list(target))
        return switch

    def _finish_switch(self) -> None:
        switch = self.switch
        assert switch is not None
        freed = [n for n in switch.source if n not in switch.target]
        for name in freed:  # a freed end-effector holds where it is, then can move
            self.ee[name].target_position = self.dyn.frame_position(name).copy()
            self.ee[name].target_rotation = self.dyn.frame_rotation(name).copy()
        interacting = [n for n in (*self.interacting, *freed) if n not in switch.target]
        self.set_contact_configuration(switch.target, interacting, self._switch_target)
        log.info("Contact switch to %s done", list(switch.target))

    def set_mode(self, mode: str) -> None:
        self.mode = checked_mode(mode)

    def set_gains(self, changes: dict[str, float]) -> None:
        gains = self.gains.updated(changes)
        if "com_stiffness_xy" in changes and self.potential is not None:
            self.k_b = self._gradient_gain(self.potential, gains.com_stiffness_xy)
        self.gains = gains

    def _gradient_gain(self, potential: BalancePotential, stiffness_xy: float) -> float:
        """:func:`gradient_gain`, the potential's curvature computed once."""
        cached = self._curvature
        if cached is None or cached[0] is not potential:
            cached = self._curvature = (potential, optimum_curvature(potential))
        return gradient_gain(potential, stiffness_xy, cached[1])


def _moved(old: Contact, new: Contact) -> bool:
    """Did a contact's actuation set move by more than ACTUATION_TOLERANCE?"""
    if (old.actuation_rows is None) != (new.actuation_rows is None):
        return True
    if old.actuation_rows is None or new.actuation_rows is None:
        return False
    (a0, b0), (a1, b1) = old.actuation_rows, new.actuation_rows
    scale_a = max(float(np.abs(a0).max()), 1e-9)
    scale_b = max(float(np.abs(b0).max()), 1e-9)
    return (
        float(np.abs(a1 - a0).max()) > ACTUATION_TOLERANCE * scale_a
        or float(np.abs(b1 - b0).max()) > ACTUATION_TOLERANCE * scale_b
    )


def _qp_constraint(contact: Contact) -> ContactConstraint:
    a_world, b = contact.hrep_world_axes
    return ContactConstraint(contact.name, contact.position.copy(), a_world, b)
