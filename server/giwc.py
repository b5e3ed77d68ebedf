"""The GIWC (paper eq. 8) and the balance potential H on it (eq. 9–16).

**GIWC.** The set of total wrenches the balancing contacts can exert on the robot is
the Minkowski sum of the contacts' wrench sets (eq. 8), each mapped to the world.
:func:`compute_giwc` returns it as ``A ŵ ≤ b`` with unit rows, no duplicate or
redundant faces, in a **normalized wrench space** (below). Two routes:

``method="exact"``
    The exact sum (:func:`server.wrench_polyhedra.minkowski_sum`, ``"robust"``):
    extreme points of the sum pruned contact by contact with qhull, facets united
    with cdd's Cayley-embedding rows, every row checked against the generators.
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
    to keep the face count — and the cost — low). The sum of these subsets is inside
    the exact GIWC; a margin of :data:`FAST_MARGIN` (0.01 N) keeps it inside despite
    round-off. The gap is measured in ``benchmarks/bench_giwc.py``.

Both routes convert with qhull and keep only rows verified against the exact
generators (:mod:`server.wrench_polyhedra`): pycddlib's float double description
alone silently lost facets on about half of random yawed stances.

**Normalization (frame invariance, beyond the paper).** H = Σ 1/d_i depends on the
moment point and on the length unit (DESIGN.md). We use ``ŵ = (f, τ_r / L)``:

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

**Potential.** For a CoM at (x_c, y_c) and interaction wrenches ``F_int`` acting on
the robot, static equilibrium (eq. 9) gives the balancing wrench at the origin
``w_bal = −Σ w_int + (0, 0, mg, mg y_c, −mg x_c, 0)`` (eq. 12 with g0 = (0, 0, −g));
it is affine in (x_c, y_c): ``d(c) = d0 + G c`` with ``G`` (m, 2). Then
``H = Σ w_i/d_i`` (eq. 13, with the face weights w_i ≈ 1 below),
``∇H = −Gᵀ (w d^{−2})`` (eq. 14, signs for this convention; checked against finite
differences in the tests), ``∇²H = 2 Gᵀ diag(w d^{−3}) G`` (positive semi-definite:
H is convex where all d_i > 0). Outside the GIWC H is +inf
and ``feasible`` is False — never NaN.

**Near-parallel faces (beyond the paper).** Near-degenerate stances (feet yawed
1e-4 rad apart) have clusters of sliver faces whose number is decided by round-off;
each would add a full 1/d_i to H, the duplicate-face bias of DESIGN.md in a softer
form. So H weighs each face by ``w_i = 1 / Σ_j exp(−(‖a_i − a_j‖/θ)²)`` with
θ = :data:`PARALLEL_FACE_SCALE` (1 mrad): ``H = Σ w_i/d_i``. A cluster of n nearly
equal faces counts about once, an isolated face has w_i = 1 to machine precision
(faces of a generic stance are ≫ θ apart), the weights vary smoothly with the
stance (no threshold), and H stays convex. Every face decides feasibility and margin.

Public API: :func:`compute_giwc` → :class:`Giwc`; :class:`BalancePotential`
(``evaluate``, ``hessian``, ``margin``, ``face_distances``, ``balancing_wrench``,
``update_interaction``, ``update_interaction_wrench_at_origin``, ``argmin``);
:class:`InteractionWrench`; :func:`stance_normalization`;
:func:`static_equilibrium_lp` (exact feasibility by LP, no GIWC).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog

from server.contact_model import Contact, skew, wrench_contact_to_world
from server.errors import ContactError, GeometryError
from server.wrench_polyhedra import (
    HRep,
    VRep,
    chebyshev_center,
    hrep_from_vrep,
    minkowski_sum,
    minkowski_sum_vrep,
    support_function,
    vrep_from_hrep,
)

FloatArray = npt.NDArray[np.float64]
GiwcMethod = Literal["fast", "exact"]

GRAVITY = 9.81
"""g [m/s²]; gravity is g0 = (0, 0, −g) in the world (z up)."""
FAST_MARGIN = 1e-2
"""[N] (normalized units) taken off every offset of the fast GIWC. Facets thinner
than 1e-6 of the generators' size (near-degenerate stances) cannot be resolved in
floating point and may be dropped, which enlarges the set by at most ~1e-6 |ŵ|:
the margin keeps the fast GIWC inside the exact one for wrenches up to 10 kN."""
PARALLEL_FACE_SCALE = 1e-3
"""θ [rad] of the near-parallel face weights of H (module docstring)."""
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
        """(m,) weights w_i of the faces in H (module docstring), 1 for a face with
        no near-parallel neighbour."""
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
        if c.max_normal_force is None:
            rays.append(c.cone_rays_local @ m.T)
            lines.append(c.cone_lines_local @ m.T)
        else:
            span = c.max_normal_force - c.min_normal_force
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
    if method not in ("fast", "exact"):
        raise GeometryError(f"method must be 'fast' or 'exact', got {method!r}")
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
    maps = [_contact_to_normalized(c, ref, length) for c in contacts]
    summands = tuple(
        c.generators_local.transformed(m) for c, m in zip(contacts, maps, strict=True)
    )
    generators: VRep | None
    if method == "exact":
        hrep, generators = minkowski_sum(summands, method="robust")
    else:
        cone, bounded = _fast_summands(contacts, maps)
        count = math.prod(len(v.points) for v in bounded) if bounded else 1
        if count <= MAX_BOUNDED_PRODUCT:
            generators = minkowski_sum_vrep([cone, *bounded])
            hrep = hrep_from_vrep(generators, method="qhull")
        else:
            hrep, generators = minkowski_sum([cone, *bounded], method="robust")
    if len(hrep) == 0:
        raise GeometryError("the GIWC has no faces: contacts can exert any wrench?")
    if method == "fast":
        hrep = HRep(hrep.A, hrep.b - FAST_MARGIN)
    for arr in (hrep.A, hrep.b):
        arr.flags.writeable = False
    return Giwc(
        A=hrep.A,
        b=hrep.b,
        reference_point=ref,
        characteristic_length=length,
        method=method,
        contact_names=tuple(names),
        summands=summands,
        vrep=generators,
    )


# --- interaction wrenches ------------------------------------------------------------


@dataclass(frozen=True)
class InteractionWrench:
    """A wrench acting ON the robot: force [N] at ``point`` [m] plus a pure torque."""

    point: tuple[float, float, float]
    force: tuple[float, float, float]
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)


InteractionLike = InteractionWrench | tuple[npt.ArrayLike, npt.ArrayLike, npt.ArrayLike]


def _triple(v: npt.ArrayLike) -> tuple[float, float, float]:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    x, y, z = v  # type: ignore[misc]
    return float(x), float(y), float(z)


def interaction_wrench_at_origin(wrenches: Iterable[InteractionLike]) -> FloatArray:
    """(6,) total wrench at the world origin of interaction wrenches on the robot.

    Plain-float arithmetic: a few µs for a few wrenches (np.cross alone costs more).
    """
    fx = fy = fz = tx = ty = tz = 0.0
    for w in wrenches:
        if isinstance(w, InteractionWrench):
            p, f, t = w.point, w.force, w.torque
        else:
            p, f, t = w
        px, py, pz = _triple(p)
        ax, ay, az = _triple(f)
        bx, by, bz = _triple(t)
        fx += ax
        fy += ay
        fz += az
        tx += bx + py * az - pz * ay
        ty += by + pz * ax - px * az
        tz += bz + px * ay - py * ax
    return np.array([fx, fy, fz, tx, ty, tz])


# --- the potential -------------------------------------------------------------------


class PotentialEvaluation(NamedTuple):
    """H, ∇H and feasibility at one CoM position."""

    value: float
    """H = Σ w_i/d_i (eq. 13, face weights w_i ≈ 1) [1/N]; +inf outside the GIWC."""
    gradient: FloatArray
    """(2,) ∂H/∂(x_c, y_c) (eq. 14) [1/(N·m)]. Outside: the gradient of the violation
    Σ max(0, −d_i) [N/m] (descending it leads back inside)."""
    feasible: bool
    """All d_i > 0."""


@dataclass(frozen=True)
class ArgminResult:
    """Minimizer of H over the CoM position (eq. 16)."""

    feasible: bool
    """False when no CoM position puts w_bal strictly inside the GIWC."""
    converged: bool
    com_xy: FloatArray | None
    """(2,) optimal (x_c, y_c) [m]; None when infeasible."""
    potential: float
    """H at com_xy [1/N]; +inf when infeasible."""
    margin: float
    """min_i d_i at com_xy [N]; −inf when infeasible."""
    balancing_wrench_at_origin: FloatArray | None
    """(6,) w_bal (eq. 12) at com_xy, world origin, physical units [N, N·m]."""
    iterations: int


class BalancePotential:
    """H(x_c, y_c) of eq. (13) for one GIWC, mass and set of interaction wrenches.

    Rebuild it when the contact set changes (with a new :class:`Giwc`); call
    :meth:`update_interaction` every tick (a few µs).
    """

    def __init__(
        self,
        giwc: Giwc,
        mass: float,
        interaction_wrenches: Iterable[InteractionLike] = (),
    ) -> None:
        """Args:
        giwc: from :func:`compute_giwc`.
        mass: robot mass m [kg], > 0.
        interaction_wrenches: on the robot, as :class:`InteractionWrench` or
            ``(point, force, torque)`` triples.
        """
        if not (math.isfinite(mass) and mass > 0.0):
            raise GeometryError(f"mass must be finite and > 0 kg, got {mass}")
        self.giwc = giwc
        self.mass = float(mass)
        weight = self.mass * GRAVITY
        length = giwc.characteristic_length
        ref = giwc.reference_point
        a = np.ascontiguousarray(giwc.A)
        self._a = a
        self._n = giwc.normalization
        # ŵ_bal(c) = −N w_int + (0, 0, mg, mg (y_c − r_y)/L, −mg (x_c − r_x)/L, 0)
        gravity_at_zero = np.array(
            [0.0, 0.0, weight, -weight * ref[1] / length, weight * ref[0] / length, 0.0]
        )
        self._gravity_at_zero = gravity_at_zero
        self._d0_base = giwc.b - a @ gravity_at_zero
        self._an = a @ self._n  # rows on physical wrenches at the origin
        # ∂d/∂x_c = A_τy mg/L, ∂d/∂y_c = −A_τx mg/L (from the gravity moment)
        self._G = np.ascontiguousarray(np.c_[a[:, 4], -a[:, 3]] * (weight / length))
        self._w = giwc.potential_weights
        self._Gw = np.ascontiguousarray(self._G * self._w[:, None])
        self._d0 = self._d0_base.copy()
        self._w_int = np.zeros(6)
        self.update_interaction(interaction_wrenches)

    # -- interaction updates (per tick) --

    @property
    def interaction_wrench_at_origin(self) -> FloatArray:
        """(6,) current total interaction wrench at the world origin [N, N·m]."""
        return self._w_int.copy()

    @property
    def offsets(self) -> FloatArray:
        """(m,) d0: face distances at (x_c, y_c) = (0, 0) [N]."""
        return self._d0.copy()

    @property
    def slopes(self) -> FloatArray:
        """(m, 2) G: ∂d/∂(x_c, y_c) [N/m]."""
        return self._G.copy()

    def update_interaction(
        self, interaction_wrenches: Iterable[InteractionLike]
    ) -> None:
        """Replace the interaction wrenches (on the robot); O(m) numpy work."""
        self.update_interaction_wrench_at_origin(
            interaction_wrench_at_origin(interaction_wrenches)
        )

    def update_interaction_wrench_at_origin(self, wrench: npt.ArrayLike) -> None:
        """Replace the interaction wrenches by their total (6,) at the world origin."""
        w = np.asarray(wrench, dtype=float)
        self._w_int[:] = w
        # d0 = b − A ŵ_bal(0) = d0_base + (A N) w_int
        np.dot(self._an, w, out=self._d0)
        self._d0 += self._d0_base

    # -- evaluation (per tick) --

    def face_distances(self, com_xy: npt.ArrayLike) -> FloatArray:
        """(m,) d_i (eq. 11) [N] at the CoM position (x_c, y_c) [m]."""
        return self._d0 + self._G @ np.asarray(com_xy, dtype=float)

    def margin(self, com_xy: npt.ArrayLike) -> float:
        """min_i d_i [N]: > 0 inside the GIWC, ≤ 0 outside."""
        return float(self.face_distances(com_xy).min())

    def evaluate(self, com_xy: npt.ArrayLike) -> PotentialEvaluation:
        """H (eq. 13), ∇H (eq. 14) and feasibility at (x_c, y_c) [m]."""
        d = self._d0 + self._G @ np.asarray(com_xy, dtype=float)
        if d.min() <= 0.0:
            grad = -self._G[d <= 0.0].sum(axis=0)
            return PotentialEvaluation(math.inf, grad, False)
        inv = 1.0 / d
        # eq. (13)-(14) with face weights: ∂(w_i/d_i)/∂c = −w_i G_i / d_i²
        return PotentialEvaluation(
            float(inv @ self._w), -((inv * inv) @ self._Gw), True
        )

    def hessian(self, com_xy: npt.ArrayLike) -> FloatArray:
        """(2, 2) ∇²H = 2 Gᵀ diag(w d⁻³) G [1/(N·m²)]; zeros outside the GIWC."""
        d = self.face_distances(com_xy)
        if d.min() <= 0.0:
            return np.zeros((2, 2))
        return (self._Gw * (2.0 / d**3)[:, None]).T @ self._G

    def balancing_wrench(self, com_xy: npt.ArrayLike) -> FloatArray:
        """(6,) w_bal (eq. 12) at the world origin [N, N·m] for the CoM at (x_c, y_c).

        The total wrench the balancing contacts must exert on the robot.
        """
        x, y = float(com_xy[0]), float(com_xy[1])  # type: ignore[index]
        weight = self.mass * GRAVITY
        grav = np.array([0.0, 0.0, weight, weight * y, -weight * x, 0.0])
        return grav - self._w_int

    # -- eq. (16) --

    def argmin(
        self,
        initial_com_xy: npt.ArrayLike | None = None,
        tolerance: float = 1e-14,
        max_iterations: int = 100,
    ) -> ArgminResult:
        """Minimize H over (x_c, y_c) (eq. 16): damped Newton, analytic Hessian.

        Starts from ``initial_com_xy`` if it is strictly feasible, else from the
        Chebyshev centre of the feasible CoM region (an LP). Stops when the Newton
        decrement λ²/2 ≤ tolerance·H. ``converged`` is False if the iteration limit
        is hit or H keeps decreasing without bound (unbounded region).
        """
        start = None
        if initial_com_xy is not None:
            c0 = np.asarray(initial_com_xy, dtype=float)
            if c0.shape == (2,) and np.all(np.isfinite(c0)) and self.margin(c0) > 0:
                start = c0
        length = self.giwc.characteristic_length
        ref_xy = self.giwc.reference_point[:2]
        if start is None:
            start, radius = chebyshev_center(
                -self._G, self._d0, radius_cap=1e3 * length
            )
            if not radius > 1e-12 * length or self.margin(start) <= 0.0:
                return ArgminResult(False, False, None, math.inf, -math.inf, None, 0)
        c = start.copy()
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):  # noqa: B007
            val, grad, _ = self.evaluate(c)
            hess = self.hessian(c)
            hess += np.eye(2) * (1e-15 * np.trace(hess))
            step = -np.linalg.solve(hess, grad)
            decrement = float(-grad @ step)
            if decrement <= 2.0 * tolerance * val:
                converged = True
                break
            slope = self._G @ step
            d = self.face_distances(c)
            shrinking = slope < 0.0
            alpha = 1.0
            if np.any(shrinking):
                alpha = min(1.0, 0.99 * float(np.min(-d[shrinking] / slope[shrinking])))
            while alpha > 1e-16:
                trial = c + alpha * step
                new_val = self.evaluate(trial).value
                if new_val <= val - 0.25 * alpha * decrement:
                    break
                alpha *= 0.5
            else:
                converged = True  # no more progress at machine precision
                break
            c = trial
            if np.linalg.norm(c - ref_xy) > 1e3 * length:
                break  # H decreasing without bound: unbounded feasible region
        val = self.evaluate(c).value
        return ArgminResult(
            feasible=True,
            converged=converged,
            com_xy=c,
            potential=val,
            margin=self.margin(c),
            balancing_wrench_at_origin=self.balancing_wrench(c),
            iterations=it,
        )


# --- exact feasibility by LP (no GIWC) ----------------------------------------------


@dataclass(frozen=True)
class EquilibriumLP:
    """Result of :func:`static_equilibrium_lp`."""

    feasible: bool
    contact_wrenches_local: FloatArray | None
    """(k, 6) per-contact wrenches (contact point, contact axes) when feasible."""
    message: str


def static_equilibrium_lp(
    contacts: Sequence[Contact],
    mass: float,
    com: npt.ArrayLike,
    interaction_wrench: npt.ArrayLike | None = None,
) -> EquilibriumLP:
    """Exact static feasibility: do per-contact wrenches in their sets balance gravity
    and the interaction wrench? An LP (HiGHS) over the 6k contact wrenches.

    Args:
        contacts: balancing contacts.
        mass: [kg]. com: (3,) CoM position [m].
        interaction_wrench: (6,) total interaction wrench on the robot at the world
            origin [N, N·m] (see :func:`interaction_wrench_at_origin`).
    """
    com = np.asarray(com, dtype=float)
    weight = mass * GRAVITY
    w_int = (
        np.zeros(6) if interaction_wrench is None else np.asarray(interaction_wrench)
    )
    required = np.array([0.0, 0.0, weight, weight * com[1], -weight * com[0], 0.0])
    required = required - w_int
    k = len(contacts)
    a_eq = np.hstack([c.wrench_to_world() for c in contacts])
    blocks = [c.hrep_local for c in contacts]
    rows = sum(len(b) for _, b in blocks)
    a_ub = np.zeros((rows, 6 * k))
    b_ub = np.zeros(rows)
    r = 0
    for i, (a_i, b_i) in enumerate(blocks):
        a_ub[r : r + len(b_i), 6 * i : 6 * i + 6] = a_i
        b_ub[r : r + len(b_i)] = b_i
        r += len(b_i)
    res = linprog(
        np.zeros(6 * k),
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=a_eq,
        b_eq=required,
        bounds=[(None, None)] * (6 * k),
        method="highs",
    )
    if res.status == 0:
        return EquilibriumLP(True, res.x.reshape(k, 6), "feasible")
    if res.status == 2:
        return EquilibriumLP(False, None, "infeasible")
    raise GeometryError(f"equilibrium LP failed: {res.message}")
