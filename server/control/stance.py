"""The controller's stance: contact models at the end-effector poses, their frames,
and the GIWC potential of a stance.

Contacts are placed where the end-effectors are, with frames free of
near-degeneracies (:func:`regularized_ground_poses`): soles on the floor take the
floor's normal, feet almost aligned share one yaw and height, and a supporting hand
takes the measured surface normal. The GIWC (eq. 8) is computed in the stance's own
heading and rotated back (:func:`stance_potential`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from server.control.config import FOOT_CONTACT, HAND_CONTACT, EndEffector
from server.core.errors import ControlError
from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics
from server.stability.actuation import (
    LimbActuation,
    actuation_rows_local,
    moved_to_point,
)
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact
from server.stability.giwc import compute_giwc, stance_normalization


def contact_models(
    names: Sequence[str],
    dyn: RobotDynamics,
    end_effectors: dict[str, EndEffector],
    surface_normals: dict[str, FloatArray],
    frames: dict[str, tuple[FloatArray, FloatArray]] | None = None,
    actuation: dict[str, LimbActuation] | None = None,
) -> list[Contact]:
    """Contact models (eq. 6) of end-effectors at their current frame poses, or at
    ``frames[name]`` (position, rotation) for those it names (a lifted foot's
    spot, to be put back down). ``actuation[name]``: that contact's limb at the
    current posture (:func:`limb_actuation`), intersected with its set (eq. A2)."""
    frames = frames or {}
    actuation = actuation or {}

    def frame_of(name: str) -> tuple[FloatArray, FloatArray]:
        if name in frames:
            return frames[name][0].copy(), frames[name][1].copy()
        return dyn.frame_position(name).copy(), dyn.frame_rotation(name).copy()

    unknown = sorted(set(names) - set(end_effectors))
    if unknown:
        raise ControlError(
            f"Unknown end-effector(s) {unknown}; valid: {', '.join(end_effectors)}"
        )
    contacts = []
    feet = [n for n in names if end_effectors[n].kind == "foot"]
    poses = regularized_ground_poses({n: frame_of(n) for n in feet})
    for name in names:
        params = FOOT_CONTACT if end_effectors[name].kind == "foot" else HAND_CONTACT
        position, rotation = frame_of(name)
        if name in poses:
            position, rotation = poses[name]
        elif end_effectors[name].kind == "hand" and name in surface_normals:
            rotation = frame_from_normal(surface_normals[name], rotation)
        limb = actuation.get(name)
        rows = None
        if limb is not None:
            rows = actuation_rows_local(at_point(limb, dyn, name, position), rotation)
        contacts.append(
            Contact(
                name=name,
                position=position,
                rotation=rotation,
                half_extents=tuple(
                    h * share
                    for h, share in zip(
                        end_effectors[name].half_extents, params.sole_share, strict=True
                    )
                ),
                friction=params.friction,
                min_normal_force=params.min_normal_force,
                # with its limb's set, the limb's own cap replaces the fixed one
                max_normal_force=None if rows is not None else params.max_normal_force,
                actuation_rows=rows,
            )
        )
    return contacts


ACTUATION_SHARE = 0.85
"""Share of each joint's effort limit the balancing wrench may take in the
actuation-aware sets (eq. A2); the rest is left to what eq. (7) adds on top — the
null-space posture task, joint damping, the interaction compliances."""


def limb_actuation(
    dyn: RobotDynamics,
    name: str,
    joints: npt.NDArray[np.intp],
    effort_limits: FloatArray,
    joint_names: Sequence[str] = (),
    share: float = ACTUATION_SHARE,
) -> LimbActuation:
    """End-effector ``name``'s limb at the posture of the last ``dyn.update``
    (eq. A1), Jacobian at the frame's origin.

    ``joints`` index τ (Pinocchio joint order, :func:`limb_joints`). The weight the
    limb carries, g_l = m g J_com,lᵀ e_z, is the gravity part of eq. (7): in CoM
    coordinates the limb's joints see −J̄ᵀ F = −J_lᵀ F + J_com,lᵀ Σ f, and with the
    contacts carrying the weight Σ f ≈ m g e_z (a generalized-gravity identity,
    checked against Pinocchio in the tests).
    """
    jac = dyn.frame_jacobian(name)[:, 6 + joints]
    gravity = dyn.mass * dyn.gravity_acceleration * dyn.com_jacobian[2, 6 + joints]
    return LimbActuation(
        jacobian=jac,
        gravity_torque=gravity,
        effort_limit=share * effort_limits[joints],
        joint_names=tuple(joint_names[j] for j in joints) if joint_names else (),
    )


def at_point(
    limb: LimbActuation, dyn: RobotDynamics, name: str, point: FloatArray
) -> LimbActuation:
    """The same limb with its Jacobian moved from the frame's origin to ``point``
    (a foot's contact point is levelled by up to a few mm)."""
    return moved_to_point(limb, point - dyn.frame_position(name))


def stance_potential(
    contacts: Sequence[Contact],
    foot_names: Collection[str],
    mass: float,
    gravity: float,
) -> BalancePotential:
    """H (eq. 13) on the GIWC (eq. 8) of these contacts, for mass [kg] and g [m/s²].

    The GIWC is computed in the stance's own heading (feet axis-aligned) and
    rotated back: exact, since the normalized GIWC turns with the stance, and
    it keeps cdd's floating point away from almost-axis-aligned generators, on
    which it drops faces (a sole yawed by 0.02° lost 6 of its 16).
    """
    feet = [c for c in contacts if c.name in foot_names]
    yaw = 0.0
    if feet:
        yaws = [math.atan2(c.rotation[1, 0], c.rotation[0, 0]) for c in feet]
        yaw = math.atan2(float(np.mean(np.sin(yaws))), float(np.mean(np.cos(yaws))))
    if abs(yaw) < 1e-12:
        return BalancePotential(
            compute_giwc(contacts, method="fast"), mass, gravity=gravity
        )
    ref, length = stance_normalization(contacts)
    rot = yaw_matrix(-yaw)
    canonical = [
        replace(
            c,
            position=ref + rot @ (c.position - ref),
            rotation=clean_rotation(rot @ c.rotation),
        )
        for c in contacts
    ]
    giwc = compute_giwc(
        canonical, method="fast", reference_point=ref, characteristic_length=length
    )
    # with R = Rz(yaw), A_world = A blockdiag(Rᵀ, Rᵀ)
    back = yaw_matrix(yaw)
    a = np.hstack([giwc.A[:, :3] @ back.T, giwc.A[:, 3:] @ back.T])
    a.flags.writeable = False
    # keep only what is rotated back: the H-rep (summands and generators stay in
    # the canonical frame, so they are dropped rather than left inconsistent)
    giwc = replace(
        giwc,
        A=a,
        contact_names=tuple(c.name for c in contacts),
        summands=(),
        vrep=None,
    )
    return BalancePotential(giwc, mass, gravity=gravity)


FLAT_GROUND_TILT = np.radians(5.0)
"""A sole tilted less than this from the floor is in contact with the floor [rad]."""


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """a × b for 3-vectors: ~3 µs, where np.cross takes ~28 µs (numpy 2.4)."""
    return np.array(
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    )


def surface_aligned(rotation: FloatArray) -> FloatArray:
    """The contact frame of a sole on the floor: the floor's normal, the sole's yaw.

    The contact surface is the floor, not the sole's (slightly rolled) link frame:
    a 0.1° roll of the ankle must not tilt the contact wrench cone.
    """
    z_sole = rotation[:, 2]
    if np.arccos(np.clip(z_sole[2], -1.0, 1.0)) > FLAT_GROUND_TILT:
        return rotation
    x = rotation[:, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([x, cross3(z, x), z])


def frame_from_normal(normal: FloatArray, reference: FloatArray) -> FloatArray:
    """A contact frame whose z is the surface normal (into the robot) and whose x is
    the reference frame's x projected on the surface."""
    z = normal / np.linalg.norm(normal)
    x = reference[:, 0] - (reference[:, 0] @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = reference[:, 1] - (reference[:, 1] @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, cross3(z, x), z])


def yaw_matrix(yaw: float) -> FloatArray:
    c, s_ = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])


def clean_rotation(rotation: FloatArray) -> FloatArray:
    """Zero the round-off left in an almost axis-aligned rotation, re-orthonormalize."""
    r = np.where(np.abs(rotation) < 1e-9, 0.0, rotation)
    u, _, vt = np.linalg.svd(r)
    return u @ vt


SAME_YAW = np.radians(1.0)
"""Feet whose yaws differ by less than this get the mean yaw [rad]."""
SAME_HEIGHT = 0.002
"""Feet whose heights differ by less than this get the mean height [m]."""


def regularized_ground_poses(
    poses: dict[str, tuple[FloatArray, FloatArray]],
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Contact frames of soles on the floor, free of near-degeneracies.

    Each sole frame takes the floor's normal (:func:`surface_aligned`). Feet whose
    yaws differ by under 1° take their mean yaw, and heights within 2 mm their mean:
    a 0.04° relative yaw splits every GIWC face into near-duplicates, each of which
    adds its own 1/d_i to H = Σ 1/d_i and so pulls its minimizer (docs/design-notes.md,
    "The duplicate-face bias of H"), and defeats floating-point cdd — for a
    modelling change far below what the sole's friction pyramid resolves.
    """
    out = {n: (p.copy(), surface_aligned(r)) for n, (p, r) in poses.items()}
    flat = [n for n, (_, r) in out.items() if abs(r[2, 2] - 1.0) < 1e-12]
    if len(flat) < 2:
        return out
    yaws = np.array([math.atan2(out[n][1][1, 0], out[n][1][0, 0]) for n in flat])
    mean_yaw = math.atan2(np.sin(yaws).mean(), np.cos(yaws).mean())
    if np.abs(np.angle(np.exp(1j * (yaws - mean_yaw)))).max() < SAME_YAW:
        c, s_ = math.cos(mean_yaw), math.sin(mean_yaw)
        rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        for n in flat:
            out[n] = (out[n][0], rot.copy())
    heights = np.array([out[n][0][2] for n in flat])
    if heights.max() - heights.min() < SAME_HEIGHT:
        for n in flat:
            out[n][0][2] = heights.mean()
    return out
