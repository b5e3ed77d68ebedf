"""Generic polyhedron machinery for wrench sets: H/V conversion and Minkowski sums.

A polyhedron is given either by generators (:class:`VRep`: points, rays, lines —
``conv(points) + cone(rays) + span(lines)``) or by inequalities (:class:`HRep`:
``A x ≤ b``). Everything here works in any dimension n (6 for wrenches).

Conversion between the two
(:func:`~server.polyhedra.hrep_conversion.hrep_from_vrep`) and exact Minkowski sums
of H-representations are in :mod:`server.polyhedra.hrep_conversion`; the facet
checks they rely on in :mod:`server.polyhedra.facet_cleaning`.

Public API: :class:`VRep`, :class:`HRep`, :func:`normalize_rows`,
:func:`merge_duplicate_rows`, :func:`support_function`, :func:`minkowski_sum_vrep`
(as generators), :func:`vrep_from_hrep`, :func:`chebyshev_center`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cdd
import numpy as np
import numpy.typing as npt

from server.core.errors import GeometryError
from server.core.types import FloatArray
from server.polyhedra.linear_programs import solve_lp

DUPLICATE_TOLERANCE = 1e-7
"""Max-norm distance between unit normals under which two rows count as one face;
the tighter offset is kept. Facets of a near-degenerate stance closer than this
(feet yawed by < 1e-7 rad relative to each other) become one, which can enlarge the
set by ~1e-7 |x| — covered by the fast GIWC's margin."""


def _rows(a: npt.ArrayLike | None, n: int) -> FloatArray:
    if a is None:
        return np.zeros((0, n))
    arr = np.asarray(a, dtype=float)
    return arr.reshape(-1, n) if arr.size else np.zeros((0, n))


def first_of_equal_rows(keys: FloatArray) -> npt.NDArray[np.intp]:
    """Sorted indices of the first occurrence of each distinct row of ``keys``."""
    keys = np.ascontiguousarray(keys + 0.0)  # + 0.0 turns −0.0 into 0.0
    flat = keys.view(np.dtype((np.void, keys.dtype.itemsize * keys.shape[1])))
    _, first = np.unique(flat.ravel(), return_index=True)
    return np.sort(first)


@dataclass(frozen=True)
class VRep:
    """``conv(points) + cone(rays) + span(lines)`` in R^n.

    ``points`` (p, n), ``rays`` (r, n), ``lines`` (l, n); ``p ≥ 1``.
    """

    points: FloatArray
    rays: FloatArray | None = None
    lines: FloatArray | None = None

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or len(pts) == 0:
            raise GeometryError(
                f"VRep needs at least one point as a (p, n) array, got {pts.shape}"
            )
        n = pts.shape[1]
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "rays", _rows(self.rays, n))
        object.__setattr__(self, "lines", _rows(self.lines, n))

    @property
    def dim(self) -> int:
        """Ambient dimension n."""
        return int(self.points.shape[1])

    @property
    def is_bounded(self) -> bool:
        return len(self.rays) == 0 and len(self.lines) == 0

    def transformed(
        self, matrix: npt.ArrayLike, offset: npt.ArrayLike | None = None
    ) -> VRep:
        """Image under ``x ↦ M x + offset`` (offset moves points only)."""
        m = np.asarray(matrix, dtype=float)
        pts = self.points @ m.T
        if offset is not None:
            pts = pts + np.asarray(offset, dtype=float)
        return VRep(pts, self.rays @ m.T, self.lines @ m.T)

    def translated(self, offset: npt.ArrayLike) -> VRep:
        return VRep(
            self.points + np.asarray(offset, dtype=float), self.rays, self.lines
        )

    def support(self, directions: npt.ArrayLike) -> FloatArray:
        """(m,) ``max_{x∈P} a·x`` for each row a of ``directions`` (m, n); +inf where
        a ray or line leaves the halfspace."""
        return support_function([self], directions)


@dataclass(frozen=True)
class HRep:
    """``{x : A x ≤ b}`` with ``A`` (m, n), ``b`` (m,)."""

    A: FloatArray
    b: FloatArray

    @property
    def dim(self) -> int:
        return int(self.A.shape[1])

    def __len__(self) -> int:
        return int(self.A.shape[0])

    def contains(
        self, x: npt.ArrayLike, tolerance: float = 0.0
    ) -> npt.NDArray[np.bool_]:
        """Membership of one point (n,) or many (k, n), with slack ``tolerance``."""
        x = np.asarray(x, dtype=float)
        slack = self.b - x @ self.A.T
        return np.all(slack >= -tolerance, axis=-1)

    def distances(self, x: npt.ArrayLike) -> FloatArray:
        """Signed distances ``(b_i − A_i x)/‖A_i‖`` (eq. 11) of one point or many."""
        x = np.asarray(x, dtype=float)
        norms = np.linalg.norm(self.A, axis=1)
        return (self.b - x @ self.A.T) / norms


def normalize_rows(
    a: npt.ArrayLike, b: npt.ArrayLike, zero_tolerance: float = 1e-12
) -> tuple[FloatArray, FloatArray]:
    """Rows scaled to unit norm; zero rows ``0 ≤ b`` dropped.

    Raises GeometryError for a zero row with ``b < 0`` (the set is empty).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    norms = np.linalg.norm(a, axis=1)
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    zero = norms <= zero_tolerance
    if np.any(b[zero] < -zero_tolerance * scale):
        raise GeometryError("inequality 0 ≤ b with b < 0: the polyhedron is empty")
    keep = ~zero
    return a[keep] / norms[keep, None], b[keep] / norms[keep]


def merge_duplicate_rows(
    a: npt.ArrayLike, b: npt.ArrayLike, tolerance: float = DUPLICATE_TOLERANCE
) -> tuple[FloatArray, FloatArray]:
    """Unit rows with equal normals (within ``tolerance``) merged into the tightest.

    Input rows must be unit-norm. Order of first occurrences is kept.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if len(a) == 0:
        return a, b
    # exact copies first (cheap), keeping the tightest offset of each
    order = np.argsort(b, kind="stable")
    keep = np.sort(order[first_of_equal_rows(np.round(a[order], 12))])
    a, b = a[keep], b[keep]
    m = len(a)
    # coarse screen with dot products (they resolve distances only down to ~1e-8),
    # then the actual distance
    screen = 1.0 - 0.5 * max(tolerance, 1e-6) ** 2
    alive = np.ones(m, dtype=bool)
    b_out = b.copy()
    block = 1024
    for start in range(0, m, block):
        stop = min(start + block, m)
        dots = a[start:stop] @ a[start:].T
        rows, cols = np.nonzero(dots >= screen)
        later = cols > rows  # both indices are relative to `start`
        for i, j in zip(rows[later] + start, cols[later] + start, strict=True):
            if alive[i] and alive[j] and np.abs(a[i] - a[j]).max() <= tolerance:
                b_out[i] = min(b_out[i], b_out[j])
                alive[j] = False
    return a[alive], b_out[alive]


def support_function(vreps: Sequence[VRep], directions: npt.ArrayLike) -> FloatArray:
    """(m,) support function of the Minkowski sum of ``vreps`` at each direction.

    ``h(a) = Σ_j max_k a·p_jk``; +inf where ``a·r > 0`` for a ray or ``a·l ≠ 0`` for a
    line (relative tolerance 1e-9 on unit directions).
    """
    a = np.atleast_2d(np.asarray(directions, dtype=float))
    h = np.zeros(len(a))
    for v in vreps:
        h += (a @ v.points.T).max(axis=1)
        if len(v.rays):
            unb = (a @ (v.rays / np.linalg.norm(v.rays, axis=1)[:, None]).T).max(
                axis=1
            ) > 1e-9 * np.linalg.norm(a, axis=1)
            h[unb] = np.inf
        if len(v.lines):
            unb = np.abs(
                a @ (v.lines / np.linalg.norm(v.lines, axis=1)[:, None]).T
            ).max(axis=1) > 1e-9 * np.linalg.norm(a, axis=1)
            h[unb] = np.inf
    return h


def minkowski_sum_vrep(vreps: Sequence[VRep]) -> VRep:
    """Generators of the Minkowski sum: all sums of points, union of rays and lines.

    The point count is the product of the summands' counts (the naive route).
    """
    pts = vreps[0].points
    for v in vreps[1:]:
        pts = (pts[:, None, :] + v.points[None, :, :]).reshape(-1, pts.shape[1])
    rays = np.vstack([v.rays for v in vreps])
    lines = np.vstack([v.lines for v in vreps])
    return VRep(pts, rays, lines)


def vrep_from_hrep(hrep: HRep) -> VRep:
    """Generators of ``{x : A x ≤ b}`` via cdd (H→V); raises GeometryError if empty.

    Meant for small dimensions (slices, the GIWC's vertices on request).
    """
    a, b = normalize_rows(hrep.A, hrep.b)
    n = hrep.dim
    mat = cdd.matrix_from_array(np.c_[b, -a], rep_type=cdd.RepType.INEQUALITY)
    try:
        poly = cdd.polyhedron_from_matrix(mat)
    except RuntimeError:
        poly = cdd.polyhedron_from_matrix(mat, row_order=cdd.RowOrderType.LEX_MIN)
    gen = cdd.copy_generators(poly)
    arr = np.array(gen.array, dtype=float).reshape(-1, n + 1)
    lin = np.zeros(len(arr), dtype=bool)
    lin[list(gen.lin_set)] = True
    is_point = arr[:, 0] > 0.5
    if not np.any(is_point):
        raise GeometryError("the polyhedron is empty")
    points = arr[is_point & ~lin, 1:] / arr[is_point & ~lin, :1]
    if len(points) == 0:
        points = arr[is_point, 1:][:1]
    rays = arr[~is_point & ~lin, 1:]
    lines = arr[~is_point & lin, 1:]
    return VRep(points, rays, lines)


def chebyshev_center(
    a: npt.ArrayLike, b: npt.ArrayLike, radius_cap: float | None = None
) -> tuple[FloatArray, float]:
    """Centre and radius of the largest ball in ``{x : A x ≤ b}`` (LP, HiGHS).

    The radius is capped at ``radius_cap``. Without a cap, an unbounded radius is
    reported as +inf with a centre of a ball of radius 1. Returns radius −inf when
    the LP fails; a radius ≤ 0 means the set has an empty interior.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = a.shape[1]
    norms = np.linalg.norm(a, axis=1)

    def solve(cap: float | None) -> object:
        return solve_lp(
            np.r_[np.zeros(n), -1.0],
            A_ub=np.c_[a, norms],
            b_ub=b,
            bounds=[(None, None)] * n + [(None, cap)],
        )

    res = solve(radius_cap)
    if res.status == 3 and radius_cap is None:  # unbounded radius
        res = solve(1.0)
        if res.status == 0:
            return res.x[:n], math.inf
    if res.status != 0:
        return np.zeros(n), -math.inf
    return res.x[:n], float(res.x[n])
