"""This instant's overlay quantities: one :class:`Frame` per snapshot.

:func:`derive_frame` reads the newest :class:`~server.sim.values.StateSnapshot` (CoM,
body poses, the QP's contact wrenches, the hands' interaction wrenches, the F/T
foot wrenches, the external forces) and the :class:`Stance` — what depends only on
the contact configuration: the controller's contacts and GIWC (immutable, replaced
as a whole on a switch) with the view's **own**
:class:`~server.stability.balance_potential.BalancePotential`, fed the interaction
wrench from the snapshot, so nothing here touches the controller's working state.
The overlays, the plots and the status panel all draw from the same frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from server.core.types import FloatArray
from server.sim.values import SceneDescription, StateSnapshot
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact
from server.stability.giwc import Giwc
from server.stability.support_areas import support_polygon
from server.stability.wrenches import total_wrench_at_origin, zmp_of_wrenches
from server.view.overlays.geometry import (
    MIN_ZMP_NORMAL_FORCE,
    point_in_world,
)


@dataclass(frozen=True)
class SiteTable:
    """End-effector sites of a compiled model: name -> (body id, body-frame offset)."""

    sites: dict[str, tuple[int, FloatArray]]
    bodies: dict[str, int]
    """Body or alias name -> body id (for external forces)."""

    @classmethod
    def from_description(cls, scene: SceneDescription) -> SiteTable:
        return cls(dict(scene.sites), dict(scene.body_ids))

    def site_position(self, snap: StateSnapshot, name: str) -> FloatArray | None:
        entry = self.sites.get(name)
        if entry is None or entry[0] >= len(snap.body_xpos):
            return None
        body, offset = entry
        return point_in_world(snap.body_xpos[body], snap.body_xquat[body], offset)


@dataclass
class Stance:
    """What depends only on the contact configuration (rebuilt on a switch)."""

    contacts: tuple[Contact, ...]
    giwc: Giwc
    potential: BalancePotential
    """The view's own potential on the controller's GIWC."""
    support: FloatArray
    """(k, 2) support polygon [m]."""
    centre: FloatArray
    """(3,) stance centre (GIWC reference point) [m]."""
    best_margin: float
    """min d_i at the optimum of H without interaction [N] (colour reference)."""
    map_centre: FloatArray
    """(2,) what the floor map centres on: the optimum CoM position without
    interaction (eq. 16), or the stance centre [m]."""

    @classmethod
    def from_contacts(
        cls, contacts: tuple[Contact, ...], giwc: Giwc, mass: float
    ) -> Stance:
        potential = BalancePotential(giwc, mass)
        optimum = potential.argmin()
        best = optimum.margin if optimum.feasible else 1.0
        centre = giwc.reference_point.copy()
        focus = optimum.com_xy if optimum.feasible else None
        return cls(
            contacts,
            giwc,
            potential,
            support_polygon(contacts),
            centre,
            max(best, 1e-9),
            centre[:2].copy() if focus is None else np.asarray(focus, float).copy(),
        )


@dataclass
class Frame:
    """Everything the overlays and plots draw at one instant (world, SI units)."""

    time: float
    com: FloatArray
    w_int_at_origin: FloatArray
    """(6,) interaction wrenches on the robot at the origin, as the balancing law
    counts them (commanded, or blended with the F/T reading while a limb gives
    way)."""
    margin: float
    """min d_i [N] at the CoM (> 0 inside the GIWC)."""
    margin_ratio: float
    potential: float
    """H [1/N], inf outside."""
    com_force_xy: FloatArray
    """(2,) −k_b ∇H [N] (eq. 15 without damping)."""
    zmp_commanded: FloatArray | None
    zmp_measured: FloatArray | None
    commanded_points: FloatArray
    commanded_forces: FloatArray
    measured_points: FloatArray
    measured_forces: FloatArray
    hand_points: FloatArray
    hand_forces: FloatArray
    hand_force_by_name: dict[str, FloatArray]
    external: list[tuple[FloatArray, FloatArray, str]] = field(default_factory=list)
    fallen: bool = False
    """The robot has fallen: the controller's forces and margins mean nothing."""
    """(world point, force, source) of each active external force."""


def _as_array(values: Sequence[Sequence[float]], width: int) -> FloatArray:
    return np.asarray(values, dtype=float).reshape(-1, width)


def derive_frame(
    snap: StateSnapshot, sites: SiteTable, stance: Stance | None, k_b: float
) -> Frame:
    """The overlay quantities of one snapshot (cheap: a few hundred µs)."""
    com = np.asarray(snap.com, dtype=float)
    hand_pts, hand_f, by_name, w_int = _interaction_wrenches(snap, sites)
    cmd_pts, cmd_f, ground = _commanded_contact_wrenches(snap, stance)
    plane = float(np.mean([p[2] for p, _ in ground])) if ground else 0.0
    meas_pts, meas_f, meas_pairs = _measured_foot_wrenches(snap, sites)
    h, margin, ratio, grad_force = _potential_at_com(stance, com, w_int, k_b)
    return Frame(
        time=snap.time,
        com=com,
        w_int_at_origin=w_int,
        margin=margin,
        margin_ratio=ratio,
        potential=h,
        com_force_xy=grad_force,
        zmp_commanded=zmp_of_wrenches(ground, plane, MIN_ZMP_NORMAL_FORCE)
        if ground
        else None,
        zmp_measured=zmp_of_wrenches(meas_pairs, plane, MIN_ZMP_NORMAL_FORCE)
        if meas_pairs
        else None,
        commanded_points=cmd_pts,
        commanded_forces=cmd_f,
        measured_points=meas_pts,
        measured_forces=meas_f,
        hand_points=hand_pts,
        hand_forces=hand_f,
        hand_force_by_name=by_name,
        external=_external_forces(snap, sites),
        fallen=snap.status == "fallen",
    )


def _interaction_wrenches(
    snap: StateSnapshot, sites: SiteTable
) -> tuple[FloatArray, FloatArray, dict[str, FloatArray], FloatArray]:
    """The interaction wrenches (commanded F_int on the robot) at the hand frames:
    points, forces, force by end-effector, and the total at the origin of the ones
    the balancing law counts (the commanded ones, or blended with the F/T reading
    while a limb gives way: the margin and H the controller sees)."""
    ctrl = snap.controller
    hand_pts, hand_f, by_name, positions = [], [], {}, {}
    for name, wrench in (ctrl.interaction_wrenches or {}).items():
        p = sites.site_position(snap, name)
        if p is None:
            continue
        w = np.asarray(wrench, dtype=float)
        hand_pts.append(p)
        hand_f.append(w[:3])
        by_name[name] = w[:3]
        positions[name] = p
    pairs = [
        (positions[name], np.asarray(w, dtype=float))
        for name, w in (ctrl.law_interaction_wrenches or {}).items()
        if name in positions
    ]
    w_int = total_wrench_at_origin(pairs)
    return _as_array(hand_pts, 3), _as_array(hand_f, 3), by_name, w_int


def _commanded_contact_wrenches(
    snap: StateSnapshot, stance: Stance | None
) -> tuple[FloatArray, FloatArray, list[tuple[FloatArray, FloatArray]]]:
    """The commanded contact wrenches (QP) at the contact points: points, forces
    and the (point, wrench) pairs of the ground contacts (normal within 15° of
    vertical), which give the commanded ZMP."""
    cmd_pts, cmd_f, ground = [], [], []
    contact_by_name = {c.name: c for c in stance.contacts} if stance else {}
    for name, wrench in (snap.controller.contact_wrenches or {}).items():
        contact = contact_by_name.get(name)
        if contact is None:
            continue
        w = np.asarray(wrench, dtype=float)
        cmd_pts.append(contact.position)
        cmd_f.append(w[:3])
        if contact.normal[2] > math.cos(math.radians(15.0)):
            ground.append((contact.position, w))
    return _as_array(cmd_pts, 3), _as_array(cmd_f, 3), ground


def _measured_foot_wrenches(
    snap: StateSnapshot, sites: SiteTable
) -> tuple[FloatArray, FloatArray, list[tuple[FloatArray, FloatArray]]]:
    """The measured foot wrenches (F/T sensors) at the sole sites: points, forces
    and the (point, wrench) pairs loaded enough for the measured ZMP."""
    meas_pts, meas_f, meas_pairs = [], [], []
    for name, wrench in snap.foot_wrenches.items():
        p = sites.site_position(snap, name)
        if p is None:
            continue
        w = np.asarray(wrench, dtype=float)
        meas_pts.append(p)
        meas_f.append(w[:3])
        if w[2] > MIN_ZMP_NORMAL_FORCE:
            meas_pairs.append((p, w))
    return _as_array(meas_pts, 3), _as_array(meas_f, 3), meas_pairs


def _external_forces(
    snap: StateSnapshot, sites: SiteTable
) -> list[tuple[FloatArray, FloatArray, str]]:
    """(world point, force, source) of each external force on a known body."""
    external = []
    for force in snap.forces:
        body = sites.bodies.get(force.body)
        if body is None or body >= len(snap.body_xpos):
            continue
        point = point_in_world(snap.body_xpos[body], snap.body_xquat[body], force.point)
        external.append((point, np.asarray(force.force, dtype=float), force.source))
    return external


def _potential_at_com(
    stance: Stance | None, com: FloatArray, w_int: FloatArray, k_b: float
) -> tuple[float, float, float, FloatArray]:
    """H, the margin, its ratio to the best and −k_b ∇H at the CoM under the
    current interaction (inf, −inf, 0, 0 without a stance)."""
    h, margin, ratio, grad_force = math.inf, -math.inf, 0.0, np.zeros(2)
    if stance is not None:
        stance.potential.update_interaction_wrench_at_origin(w_int)
        value, grad, feasible = stance.potential.evaluate(com[:2])
        margin = stance.potential.margin(com[:2])
        ratio = margin / stance.best_margin
        h = value
        if feasible:
            grad_force = -k_b * grad
    return h, margin, ratio, grad_force
