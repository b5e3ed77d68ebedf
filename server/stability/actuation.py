"""Actuation wrench sets: what a contact's limb can push with (beyond the paper).

The paper's contact set (eq. 6) knows friction and the centre of pressure, not the
motors. Its future work (§V) is to put the actuator limits into the GIWC; on TALOS
every limit the lab meets is a joint's (an elbow of 17.9 N·m, a wrist of 3 N·m,
the torso pitch), not a contact's.

**The set.** A balancing contact at the end of a limb with joints q_l (those no other
end-effector shares: an arm, a leg) takes, in statics,

    τ_l = g_l − J_lᵀ w                                                    (A1)

where ``w = (f, τ)`` is the contact wrench on the robot at the contact point in
world axes, ``J_l`` (6 × n) the limb joints' columns of the contact point's
Jacobian (linear velocity, angular velocity, world axes) and ``g_l`` the torque the
limb's joints need with no contact wrench at all (the weight they carry, and the
rest of the controller's torque if the caller folds it in). The **actuation wrench
set** is ``{w : |τ_l| ≤ τ_max}`` elementwise — ``2n`` half-spaces:

    −J_lᵀ w ≤ τ_max − g_l,        J_lᵀ w ≤ τ_max + g_l                     (A2)

intersected with the contact's friction/CoP set (eq. 6). It is a polytope when J_l
has rank 6 (six or more independent joints), a prism otherwise. It depends on the
posture through J_l and g_l: the caller recomputes it as the robot moves.

**Sign of g_l.** With Pinocchio's ``M v̇ + h = τ + Σ Jᵀ w``, statics is
``τ = g(q) − Σ Jᵀ w``; for a serial limb only its own contact's Jacobian has columns
on its joints, so (A1) holds joint by joint.

**A normal-force cap for the fast GIWC.** The controller's GIWC is a conservative
inner approximation built from each contact's cone rays (server/stability/giwc.py).
:func:`normal_force_cap` gives the largest normal force t such that every cone ray
scaled to t, from the contact's minimum-force apex, stays in the actuation set:
by convexity ``conv(apex, apex + t r_j)`` lies inside the set, so the fast GIWC
stays inside the exact one with ``f_max = t`` — a ratio test per row (one small
matrix product), cheap enough to recompute while the robot moves.

Public API: :class:`LimbActuation`, :func:`moved_to_point`,
:func:`actuation_rows_local`, :func:`normal_force_cap`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from server.core.errors import ContactError
from server.core.types import FloatArray

RANK_TOLERANCE = 1e-9
"""Singular values of J_l below this × the largest count as zero."""


def frozen_array(a: npt.ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """``a`` as a read-only float array of ``shape``, finite, else ContactError
    (the contact model's and the limbs' inputs)."""
    try:
        arr = np.array(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ContactError(f"{name} must be numeric with shape {shape}") from exc
    if arr.shape != shape:
        raise ContactError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ContactError(f"{name} must be finite, got {arr.tolist()}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class LimbActuation:
    """The joints behind one contact at one posture (eq. A1–A2)."""

    jacobian: FloatArray
    """(6, n) J_l: the contact point's twist (linear; angular, world axes) per limb
    joint velocity [m/s, rad/s per rad/s]."""
    gravity_torque: FloatArray
    """(n,) g_l: the limb joints' torque with no contact wrench [N·m]."""
    effort_limit: FloatArray
    """(n,) τ_max > 0: |τ_l| ≤ τ_max [N·m]."""
    joint_names: tuple[str, ...] = ()
    """Names of the limb joints (messages and the API), optional."""

    def __post_init__(self) -> None:
        jac = np.asarray(self.jacobian)
        n = jac.shape[1] if jac.ndim == 2 else -1
        if n < 1:
            raise ContactError(
                f"jacobian must have shape (6, n) with n >= 1, got {jac.shape}"
            )
        set_ = object.__setattr__
        set_(self, "jacobian", frozen_array(self.jacobian, (6, n), "jacobian"))
        set_(self, "gravity_torque", frozen_array(self.gravity_torque, (n,), "gravity"))
        limit = frozen_array(self.effort_limit, (n,), "effort_limit")
        if not np.all(limit > 0.0):
            raise ContactError(f"effort_limit must be > 0 N·m, got {limit.tolist()}")
        set_(self, "effort_limit", limit)
        names = tuple(self.joint_names)
        if names and len(names) != n:
            raise ContactError(f"joint_names must name the {n} joints, got {names}")
        set_(self, "joint_names", names)

    @property
    def num_joints(self) -> int:
        return int(self.jacobian.shape[1])

    def torques(self, wrench_world: npt.ArrayLike) -> FloatArray:
        """τ_l (eq. A1) [N·m] of a contact wrench (6,) or many (k, 6), world axes at
        the contact point."""
        w = np.asarray(wrench_world, dtype=float)
        return self.gravity_torque - w @ self.jacobian

    def rows_world_axes(self) -> tuple[FloatArray, FloatArray]:
        """(2n, 6), (2n,): eq. (A2) on the wrench at the contact point, world axes."""
        jt = self.jacobian.T
        a = np.vstack([-jt, jt])
        b = np.concatenate(
            [
                self.effort_limit - self.gravity_torque,
                self.effort_limit + self.gravity_torque,
            ]
        )
        return a, b

    @property
    def full_rank(self) -> bool:
        """J_l has rank 6: the actuation set alone is bounded."""
        s = np.linalg.svd(self.jacobian, compute_uv=False)
        return len(s) >= 6 and bool(s[5] > RANK_TOLERANCE * s[0])


def moved_to_point(limb: LimbActuation, offset: npt.ArrayLike) -> LimbActuation:
    """The same limb with its Jacobian moved by ``offset`` (3,) [m] from the point
    it was taken at: v_p = v_o − (p − o) × ω."""
    offset = np.asarray(offset, dtype=float)
    if not np.any(offset):
        return limb
    jac = limb.jacobian.copy()
    jac[:3] -= np.cross(offset, jac[3:].T).T
    return replace(limb, jacobian=jac)


def actuation_rows_local(
    actuation: LimbActuation, rotation: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Eq. (A2) on the wrench at the contact point in **contact axes**.

    ``rotation`` (3, 3) is the world-from-contact rotation: ``w_world =
    blockdiag(R, R) w_local``.
    """
    rot = np.asarray(rotation, dtype=float)
    a, b = actuation.rows_world_axes()
    return np.hstack([a[:, :3] @ rot, a[:, 3:] @ rot]), b


def normal_force_cap(
    rows: tuple[FloatArray, FloatArray],
    rays: FloatArray,
    min_normal_force: float,
    name: str = "contact",
) -> float:
    """Largest normal force t [N] with ``apex + (t − f_min) r_j`` inside the set for
    every ray r_j (module docstring); +inf when no row bounds the rays.

    Args:
        rows: (A, b) of the whole contact set in contact axes (cone, bounds,
            actuation rows).
        rays: (k, 6) cone rays with f_z = 1, contact axes at the contact point.
        min_normal_force: f_min [N]; the apex is f_min along the normal.

    Raises:
        ContactError: the limb cannot even hold the apex (its weight alone, or
            f_min, asks a joint for more than its limit).
    """
    a, b = rows
    apex = np.zeros(6)
    apex[2] = min_normal_force
    room = b - a @ apex
    if np.any(room < -1e-9 * np.maximum(1.0, np.abs(b))):
        worst = int(np.argmin(room))
        raise ContactError(
            f"contact '{name}': its limb cannot hold the minimum normal force "
            f"{min_normal_force:g} N (row {worst} exceeded by {-room[worst]:.3g})"
        )
    growth = rays @ a.T  # (k, m): d(A w)/dt along each ray
    with np.errstate(divide="ignore", invalid="ignore"):
        steps = np.where(growth > 1e-12, np.maximum(room, 0.0) / growth, math.inf)
    step = float(steps.min()) if steps.size else math.inf
    return min_normal_force + step
