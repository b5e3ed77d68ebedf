"""The GIWC (paper eq. 8) of a stance, in a normalized wrench space.

**GIWC.** The set of total wrenches the balancing contacts can exert on the robot is
the Minkowski sum of the contacts' wrench sets (eq. 8), each mapped to the world.
:func:`compute_giwc` returns it as ``A ŵ ≤ b`` with unit rows, no duplicate or
redundant faces, in a **normalized wrench space** (below). Two routes:

``method="exact"``
    The exact sum (``"robust"``
    :func:`server.polyhedra.hrep_conversion.minkowski_sum`): extreme points of the
    sum pruned contact by contact with qhull, facets united with cdd's
    Cayley-embedding rows, every row checked against the generators.
    Exact but combinatorial: ~0.1–0.3 s for two feet, seconds for three contacts, a
    minute for four, and thousands of faces. A reference, not for the control loop.
``method="fast"`` (what the controller uses)
    A conservative inner approximation from one convex hull of cone generators. A
    contact with only a lower bound has ``P_i = C_i ∩ {f_z ≥ f_min}``; the shifted
    cone ``c_i + C_i`` with ``c_i`` = f_min along the normal at the contact point lies
    inside ``P_i``, since every cone row is homogeneous with a non-positive f_z
    coefficient. A contact with an upper bound contributes ``c_i + conv(0, (f_max −
    f_min) R_i)`` with ``R_i`` the 4 edges of the friction pyramid **at the contact
    point** (a truncated point-contact pyramid: its small moment capacity is dropped
    to keep the face count — and the cost — low). A point contact with actuation
    rows (its limb's joint limits) takes its limb's normal-force cap as f_max
    (:func:`server.stability.actuation.normal_force_cap`: every pyramid edge up to
    it is inside the set); a sole with actuation rows keeps its cone here — its
    leg's cap along the cone's extreme rays is far below what it carries straight
    down — and is held to its limits by the QP and the LPs instead. The sum of
    these subsets is inside the exact GIWC; a margin of :data:`FAST_MARGIN` (0.01 N)
    keeps it inside despite round-off. The gap is measured in
    ``benchmarks/bench_giwc.py``.

Both routes convert with qhull and keep only rows verified against the exact
generators (:mod:`server.polyhedra.hrep_conversion`): pycddlib's float double
description alone silently lost facets on about half of random yawed stances.

**Normalization (frame invariance, beyond the paper).** H = Σ 1/d_i depends on the
moment point and on the length unit: expressing moments in N·cm instead of N·m moved
the minimizer of H by 3.5 cm in an asymmetric stance (docs/design-notes.md, "GIWC
normalization"). We use ``ŵ = (f, τ_r / L)``:

* ``r`` — the **reference point**, the centroid of the contact positions;
* ``L`` — the **characteristic length**, the RMS distance of the sole corners to
  ``r``: ``L² = mean_i(‖p_i − r‖² + X_i² + Y_i²)`` (the 4 corners of contact i are
  ``p_i + R_i(±X_i, ±Y_i, 0)``; the cross terms cancel).

Both components of ŵ are in newtons, so d_i (eq. 11) is a distance in N. Translating
the whole stance (contacts, CoM, interaction points) by t leaves every ŵ unchanged,
so argmin H moves by exactly t; scaling all lengths by s scales r and L by s, so ŵ
and H are unchanged at the scaled CoM — argmin H is the same physical point.
Rotating the stance about the vertical rotates (f, τ/L) orthogonally: H is also
invariant under yaw. ``ŵ = N w_o`` with ``N = [[I, 0], [−[r]×/L, I/L]]`` for a wrench
``w_o`` at the world origin (:meth:`Giwc.normalize`).

The balance potential H on the GIWC (eq. 9–16) is in
:mod:`server.stability.balance_potential`, the exact LP feasibility test (no GIWC) in
:mod:`server.stability.equilibrium_lp`.

Public API: :func:`compute_giwc` → :class:`Giwc`; :func:`stance_normalization`,
:func:`normalization_matrix`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
import numpy.typing as npt

from server.core.errors import ContactError, GeometryError
from server.core.types import FloatArray
from server.polyhedra.hrep_conversion import hrep_from_vrep, minkowski_sum
from server.polyhedra.wrench_polyhedra import (
    HRep,
    VRep,
    minkowski_sum_vrep,
    support_function,
    vrep_from_hrep,
)
from server.stability.contact_model import Contact, skew, wrench_contact_to_world

GiwcMethod = Literal["fast", "exact"]

FAST_MARGIN = 1e-2
"""[N] (normalized units) taken off every offset of the fast GIWC. Facets thinner
than 1e-6 of the generators' size (near-degenerate stances) cannot be resolved in
floating point and may be dropped, which enlarges the set by at most ~1e-6 |ŵ|:
the margin keeps the fast GIWC inside the exact one for wrenches up to 10 kN."""
PARALLEL_FACE_SCALE = 1e-3
"""θ [rad] of the near-parallel face weights of H (see the docstring of
:mod:`server.stability.balance_potential`)."""
MAX_BOUNDED_PRODUCT = 200
"""Above this many point combinations, bounded summands are summed with pruning."""


# --- normalization -------------------------------------------------------------------


def stance_normalization(contacts: Sequence[Contact]) -> tuple[FloatArray, float]:
    """Reference point r (3,) [m] and characteristic length L [m] of a stance.

    r = centroid of the contact positions; L = RMS distance of the sole corners to r.
    Raises GeometryError when L = 0 (a single point contact): pass L explicitly.
    """
    positions = np.array([c.position for c in contacts])
    ref = positions.mean(axis=0)
    sq = [
        float(np.sum((c.position - ref) ** 2))
        + c.half_extents[0] ** 2
        + c.half_extents[1] ** 2
        for c in contacts
    ]
    length = math.sqrt(sum(sq) / len(sq))
    if not length > 0.0:
        raise GeometryError(
            "characteristic length is 0 (all contacts are one point); "
            "pass characteristic_length > 0 explicitly"
        )
    return ref, length


def normalization_matrix(reference_point: npt.ArrayLike, length: float) -> FloatArray:
    """(6, 6) N with ``ŵ = N w_o``: ``(f, τ_o) ↦ (f, (τ_o − r × f)/L)``."""
    out = np.eye(6)
    out[3:, :3] = -skew(reference_point) / length
    out[3:, 3:] /= length
    return out


# --- the GIWC ------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Giwc:
    """``{ŵ : A ŵ ≤ b}``, the GIWC in normalized wrench space (eq. 8).

    ŵ = (f [N], τ_r / L [N]) with τ_r the moment at :attr:`reference_point`.
    """

    A: FloatArray
    """(m, 6) unit rows."""
    b: FloatArray
    """(m,) offsets [N]; d_i = b_i − A_i ŵ is a distance [N] (eq. 11)."""
    reference_point: FloatArray
    """(3,) moment point r of the normalization [m]."""
    characteristic_length: float
    """L [m]: moments are divided by it."""
    method: GiwcMethod
    contact_names: tuple[str, ...]
    summands: tuple[VRep, ...] = field(repr=False)
    """Exact per-contact wrench sets in normalized space (for support functions)."""
    vrep: VRep | None = field(default=None, repr=False)
    """Generators (points, rays, lines) of this polyhedron in normalized space."""

    @property
    def num_faces(self) -> int:
        return int(self.A.shape[0])

    @property
    def normalization(self) -> FloatArray:
        """(6, 6) N mapping a wrench at the world origin to ŵ."""
        return normalization_matrix(self.reference_point, self.characteristic_length)

    def normalize(self, wrench_at_origin: npt.ArrayLike) -> FloatArray:
        """ŵ (…, 6) of wrenches at the world origin (…, 6) [N, N·m]."""
        w = np.asarray(wrench_at_origin, dtype=float)
        return w @ self.normalization.T

    def denormalize(self, normalized: npt.ArrayLike) -> FloatArray:
        """Wrenches at the world origin (…, 6) of ŵ (…, 6)."""
        w = np.asarray(normalized, dtype=float)
        return w @ np.linalg.inv(self.normalization).T

    def hrep_at_origin(self) -> HRep:
        """The same set on physical wrenches at the world origin: ``(A N) w_o ≤ b``."""
        return HRep(self.A @ self.normalization, self.b.copy())

    def face_distances(self, wrench_at_origin: npt.ArrayLike) -> FloatArray:
        """d_i (eq. 11) [N] of a wrench at the origin (6,) or many (k, 6) → (…, m)."""
        return self.b - self.normalize(wrench_at_origin) @ self.A.T

    def contains(
        self, wrench_at_origin: npt.ArrayLike, tolerance: float = 0.0
    ) -> bool | npt.NDArray[np.bool_]:
        """Membership with slack ``tolerance`` [N] (normalized units)."""
        inside = np.all(self.face_distances(wrench_at_origin) >= -tolerance, axis=-1)
        return bool(inside) if np.ndim(inside) == 0 else inside

    def exact_support(self, directions: npt.ArrayLike) -> FloatArray:
        """(k,) support function of the exact GIWC in normalized space at unit rows."""
        return support_function(self.summands, directions)

    def face_gap(self) -> FloatArray:
        """(m,) depth of each face inside the exact GIWC: ``h_exact(A_i) − b_i`` [N].

        Zero for ``"exact"`` (up to rounding); the conservative gap for ``"fast"``.
        """
        return self.exact_support(self.A) - self.b

    @cached_property
    def potential_weights(self) -> FloatArray:
        """(m,) weights w_i of the faces in H, 1 for a face with no near-parallel
        neighbour (:mod:`server.stability.balance_potential`)."""
        return parallel_face_weights(self.A)

    def generators(self) -> VRep:
        """Vertices, rays and lines of this polyhedron in normalized space.

        Kept from the construction; an H→V conversion (cdd) only for a Giwc built
        by hand without them.
        """
        if self.vrep is not None:
            return self.vrep
        return vrep_from_hrep(HRep(self.A, self.b))


def parallel_face_weights(
    a: npt.ArrayLike, scale: float = PARALLEL_FACE_SCALE
) -> FloatArray:
    """(m,) ``w_i = 1 / Σ_j exp(−(‖a_i − a_j‖/scale)²)`` for unit rows ``a`` (m, 6)."""
    a = np.asarray(a, dtype=float)
    out = np.empty(len(a))
    for start in range(0, len(a), 1024):  # blocks keep the m × m kernel small
        chord2 = np.maximum(2.0 - 2.0 * (a[start : start + 1024] @ a.T), 0.0)
        out[start : start + 1024] = 1.0 / np.exp(-chord2 / scale**2).sum(axis=1)
    return out


def _contact_to_normalized(c: Contact, ref: FloatArray, length: float) -> FloatArray:
    """(6, 6) local contact wrench → ŵ."""
    out = wrench_contact_to_world(c.rotation, c.position, ref)
    out[3:, :] /= length
    return out


def _point_pyramid(c: Contact) -> FloatArray:
    """(4, 6) friction-pyramid edges at the contact point, f_z = 1, zero moment."""
    mu = c.friction
    edges = [[mu, mu], [-mu, mu], [-mu, -mu], [mu, -mu]]
    return np.array([[ex, ey, 1.0, 0.0, 0.0, 0.0] for ex, ey in edges])


def _fast_summands(
    contacts: Sequence[Contact], maps: Sequence[FloatArray]
) -> tuple[VRep, list[VRep]]:
    """The cone part (apex + rays + lines) and one polytope per bounded contact."""
    apex = np.zeros(6)
    rays, lines, bounded = [], [], []
    for c, m in zip(contacts, maps, strict=True):
        normal = m[:, 2]
        apex += c.min_normal_force * normal
        # a point contact with its limb's actuation rows: the limb's cap
        # (server/stability/actuation.py); a sole keeps its cone (module docstring)
        f_max = c.giwc_max_normal_force
        if f_max is None:
            rays.append(c.cone_rays_local @ m.T)
            lines.append(c.cone_lines_local @ m.T)
        else:
            span = f_max - c.min_normal_force
            pts = np.vstack([np.zeros((1, 6)), span * _point_pyramid(c)]) @ m.T
            bounded.append(VRep(pts))
    cone = VRep(apex[None, :], np.vstack(rays) if rays else None, None)
    if lines:
        cone = VRep(cone.points, cone.rays, np.vstack(lines))
    return cone, bounded


def compute_giwc(
    contacts: Sequence[Contact],
    method: GiwcMethod = "fast",
    reference_point: npt.ArrayLike | None = None,
    characteristic_length: float | None = None,
) -> Giwc:
    """The GIWC of ``contacts`` (eq. 8) in normalized wrench space.

    Args:
        contacts: balancing contacts (distinct names).
        method: ``"fast"`` (conservative inner approximation, for the controller) or
            ``"exact"`` (robust Minkowski sum, slow: a reference).
        reference_point: (3,) moment point r [m]; default: centroid of positions.
        characteristic_length: L [m]; default: RMS corner distance to r.

    Raises:
        ContactError: no contacts, a non-Contact, or duplicate names.
        GeometryError: L = 0, or the polyhedron computation failed.
    """
    contacts = _checked_contacts(contacts)
    if method not in ("fast", "exact"):
        raise GeometryError(f"method must be 'fast' or 'exact', got {method!r}")
    ref, length = _normalization_of(contacts, reference_point, characteristic_length)
    maps = [_contact_to_normalized(c, ref, length) for c in contacts]
    summands = tuple(
        c.generators_local.transformed(m) for c, m in zip(contacts, maps, strict=True)
    )
    generators: VRep | None
    if method == "exact":
        hrep, generators = minkowski_sum(summands, method="robust")
    else:
        hrep, generators = _fast_hrep(contacts, maps)
    if len(hrep) == 0:
        raise GeometryError("the GIWC has no faces: contacts can exert any wrench?")
    for arr in (hrep.A, hrep.b):
        arr.flags.writeable = False
    return Giwc(
        A=hrep.A,
        b=hrep.b,
        reference_point=ref,
        characteristic_length=length,
        method=method,
        contact_names=tuple(c.name for c in contacts),
        summands=summands,
        vrep=generators,
    )


def _checked_contacts(contacts: Sequence[Contact]) -> list[Contact]:
    """At least one Contact, all with distinct names, else ContactError."""
    contacts = list(contacts)
    if not contacts:
        raise ContactError("contacts must hold at least one Contact, got none")
    for i, c in enumerate(contacts):
        if not isinstance(c, Contact):
            raise ContactError(
                f"contacts[{i}] must be a Contact, got {type(c).__name__}"
            )
    names = [c.name for c in contacts]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ContactError(f"contact names must be distinct; repeated: {dup}")
    return contacts


def _normalization_of(
    contacts: Sequence[Contact],
    reference_point: npt.ArrayLike | None,
    characteristic_length: float | None,
) -> tuple[FloatArray, float]:
    """(r, L): those given, else the stance's (:func:`stance_normalization`)."""
    ref_default, length_default = (
        stance_normalization(contacts)
        if reference_point is None or characteristic_length is None
        else (None, None)
    )
    ref = (
        np.asarray(reference_point, dtype=float)
        if reference_point is not None
        else ref_default
    )
    length = (
        float(characteristic_length)
        if characteristic_length is not None
        else float(length_default)  # type: ignore[arg-type]
    )
    if ref is None or ref.shape != (3,) or not np.all(np.isfinite(ref)):
        raise GeometryError(f"reference_point must be a finite (3,) array, got {ref}")
    if not (math.isfinite(length) and length > 0.0):
        raise GeometryError(f"characteristic_length must be > 0 m, got {length}")
    return ref, length


def _fast_hrep(
    contacts: Sequence[Contact], maps: Sequence[FloatArray]
) -> tuple[HRep, VRep]:
    """The fast route (module docstring): the inner approximation's H-rep, every
    offset lowered by :data:`FAST_MARGIN`, and its generators."""
    cone, bounded = _fast_summands(contacts, maps)
    count = math.prod(len(v.points) for v in bounded) if bounded else 1
    if count <= MAX_BOUNDED_PRODUCT:
        generators = minkowski_sum_vrep([cone, *bounded])
        hrep = hrep_from_vrep(generators, method="qhull")
    else:
        hrep, generators = minkowski_sum([cone, *bounded], method="robust")
    if len(hrep) == 0:
        return hrep, generators
    return HRep(hrep.A, hrep.b - FAST_MARGIN), generators
