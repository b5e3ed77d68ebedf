"""Generic polyhedron machinery for wrench sets: H/V conversion and Minkowski sums.

A polyhedron is given either by generators (:class:`VRep`: points, rays, lines —
``conv(points) + cone(rays) + span(lines)``) or by inequalities (:class:`HRep`:
``A x ≤ b``). Everything here works in any dimension n (6 for wrenches).

Conversions are made reliable in four steps, because pycddlib's floating-point double
description can silently return a wrong H-representation on degenerate input:

1. **Reduce**: express the generators in an orthonormal basis of their affine hull
   modulo the lines, so the converter sees a full-dimensional pointed polyhedron;
   centre and scale the points to unit size and the rays to unit length.
2. **Convert** with cdd (double description), with qhull (convex hull of the
   homogenized generators cut by a hyperplane, coplanar facets merged), or — for a
   Minkowski sum — with cdd on the Cayley embedding of the summands.
3. **Clean** every candidate row with the generators, which are exact: normalize it,
   drop it if some ray leaves its halfspace, set its offset to the support function
   ``h(a) = Σ_j max a·v_j`` (so it touches the polyhedron), keep it only if the face
   it touches has dimension n − 1 (a facet, not a ridge or vertex), merge duplicates.
   The result is irredundant and every row is a true facet.
4. **Lift** back to the original coordinates; an affine hull of dimension < n becomes
   pairs of opposite rows (equalities).

A missing facet cannot be detected by step 3; :func:`hrep_from_vrep` with
``method="both"`` runs cdd and qhull and keeps the union of their facets.

Public API: :class:`VRep`, :class:`HRep`, :func:`normalize_rows`,
:func:`merge_duplicate_rows`, :func:`support_function`, :func:`hrep_from_vrep`,
:func:`minkowski_sum_vrep`, :func:`minkowski_sum_hrep`, :func:`vrep_from_hrep`,
:func:`chebyshev_center`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cdd
import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from server.errors import GeometryError

FloatArray = npt.NDArray[np.float64]

RANK_TOLERANCE = 1e-9
"""Relative singular value below which a direction is dropped from an affine hull."""
TIGHT_TOLERANCE = 1e-9
"""Slack (in units of the scaled polyhedron, size ~1) under which a generator is on a
face; cdd and qhull rows are accurate to ~1e-12 there."""
FACE_EIGEN_TOLERANCE = 1e-12
"""Eigenvalue of a face's scatter matrix (scaled units²) above which it spans a
direction: a face extent below 1e-6 of the polyhedron size counts as flat."""
DUPLICATE_TOLERANCE = 1e-7
"""Distance between unit normals under which two rows are the same face."""


def _rows(a: npt.ArrayLike | None, n: int) -> FloatArray:
    if a is None:
        return np.zeros((0, n))
    arr = np.asarray(a, dtype=float)
    return arr.reshape(-1, n) if arr.size else np.zeros((0, n))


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
    m = len(a)
    if m == 0:
        return a, b
    # ‖a_i − a_j‖² = 2 − 2 a_i·a_j for unit rows
    cos_limit = 1.0 - 0.5 * tolerance**2
    alive = np.ones(m, dtype=bool)
    b_out = b.copy()
    block = 1024
    for start in range(0, m, block):
        stop = min(start + block, m)
        dots = a[start:stop] @ a[start:].T
        rows, cols = np.nonzero(dots >= cos_limit)
        later = cols > rows  # both indices are relative to `start`
        for i, j in zip(rows[later] + start, cols[later] + start, strict=True):
            if alive[i] and alive[j]:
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


# --- reduction to a full-dimensional pointed polyhedron ------------------------------


@dataclass(frozen=True)
class _Reduced:
    """Summands expressed in ``y = Uᵀ(x − origin)/scale``, full-dimensional there."""

    origin: FloatArray
    """(n,) Σ of the summands' point centroids."""
    basis: FloatArray
    """(n, k) orthonormal basis U of the affine hull's directions ⟂ the lines."""
    lines: FloatArray
    """(n, q) orthonormal basis of the lines."""
    equalities: FloatArray
    """(n, n − k − q) orthonormal normals of the affine hull."""
    scale: float
    summands: tuple[VRep, ...]
    """Scaled summands in y coordinates (k dims, no lines)."""


def _orth(vectors: FloatArray, n: int) -> FloatArray:
    """(n, r) orthonormal basis of the row span of ``vectors``."""
    if len(vectors) == 0:
        return np.zeros((n, 0))
    _, s, vt = np.linalg.svd(vectors, full_matrices=False)
    r = int(np.sum(s > RANK_TOLERANCE * max(s[0], 1e-300)))
    return vt[:r].T


def _reduce(vreps: Sequence[VRep]) -> _Reduced:
    n = vreps[0].dim
    centroids = [v.points.mean(axis=0) for v in vreps]
    spreads = [
        float(np.linalg.norm(v.points - c, axis=1).max())
        for v, c in zip(vreps, centroids, strict=True)
    ]
    size = max(spreads) if max(spreads) > 0.0 else 1.0
    unit = lambda r: r / np.linalg.norm(r, axis=1)[:, None] if len(r) else r  # noqa: E731
    lines = _orth(np.vstack([unit(v.lines) for v in vreps]), n)
    dirs = np.vstack(
        [(v.points - c) / size for v, c in zip(vreps, centroids, strict=True)]
        + [unit(v.rays) for v in vreps]
    )
    dirs = dirs - (dirs @ lines) @ lines.T
    basis = _orth(dirs, n)
    spanned = np.hstack([basis, lines])
    if spanned.shape[1] == 0:
        equalities = np.eye(n)
    else:
        vt = np.linalg.svd(spanned.T, full_matrices=True)[2]
        equalities = vt[spanned.shape[1] :].T
    scale = size
    summands = []
    for v, c in zip(vreps, centroids, strict=True):
        rays = unit(v.rays) @ basis
        rays = rays[np.linalg.norm(rays, axis=1) > 1e-12] if len(rays) else rays
        summands.append(
            VRep(((v.points - c) @ basis) / scale, unit(rays) if len(rays) else rays)
        )
    return _Reduced(
        origin=np.sum(centroids, axis=0),
        basis=basis,
        lines=lines,
        equalities=equalities,
        scale=scale,
        summands=tuple(summands),
    )


def _lift(red: _Reduced, a_y: FloatArray, b_y: FloatArray) -> HRep:
    """Rows on y (unit, offsets in scaled units) back to x, plus the equalities."""
    a = a_y @ red.basis.T
    b = b_y * red.scale + a @ red.origin
    eq = red.equalities.T
    if len(eq):
        e_b = eq @ red.origin
        a = np.vstack([a, eq, -eq])
        b = np.concatenate([b, e_b, -e_b])
    return HRep(a, b)


# --- candidate facets ---------------------------------------------------------------


def _cdd_hrep(rows: FloatArray) -> tuple[FloatArray, FloatArray]:
    """cdd V→H on homogeneous generator rows ``[t, x]``; returns (A, b)."""
    mat = cdd.matrix_from_array(rows, rep_type=cdd.RepType.GENERATOR)
    try:
        poly = cdd.polyhedron_from_matrix(mat)
    except RuntimeError:
        # cdd's float arithmetic gave up; a different insertion order usually works
        poly = cdd.polyhedron_from_matrix(mat, row_order=cdd.RowOrderType.LEX_MIN)
    out = cdd.copy_inequalities(poly)
    arr = np.array(out.array, dtype=float).reshape(-1, rows.shape[1])
    a, b = -arr[:, 1:], arr[:, 0]
    lin = sorted(out.lin_set)
    if lin:
        a = np.vstack([a, -a[lin]])
        b = np.concatenate([b, -b[lin]])
    return a, b


def _candidates_cdd(v: VRep) -> tuple[FloatArray, FloatArray]:
    rows = np.vstack(
        [np.c_[np.ones(len(v.points)), v.points], np.c_[np.zeros(len(v.rays)), v.rays]]
    )
    return _cdd_hrep(rows)


def _candidates_cayley(summands: Sequence[VRep]) -> tuple[FloatArray, FloatArray]:
    """Facets of ``Σ_j P_j`` from the Cayley embedding ``conv ∪_j ({e_j} × P_j)``.

    With λ ∈ R^{s−1} the simplex coordinates, ``Σ_j P_j = s · (C ∩ {λ = 1/s})``: each
    cdd row ``0 ≤ β + α_λ·λ + α_y·y`` becomes ``−α_y·w ≤ s β + Σ α_λ``.
    """
    s = len(summands)
    if s == 1:
        return _candidates_cdd(summands[0])
    k = summands[0].dim
    blocks = []
    for j, v in enumerate(summands):
        lam = np.zeros(s - 1)
        if j < s - 1:
            lam[j] = 1.0
        blocks.append(
            np.c_[np.ones(len(v.points)), np.tile(lam, (len(v.points), 1)), v.points]
        )
        if len(v.rays):
            blocks.append(np.c_[np.zeros((len(v.rays), s)), v.rays])
    a_full, b_full = _cdd_hrep(np.vstack(blocks))
    # a_full = −α; rows: a_full·(λ, y) ≤ b_full
    a_lam, a_y = a_full[:, : s - 1], a_full[:, s - 1 :]
    assert a_y.shape[1] == k
    return a_y, s * b_full - a_lam.sum(axis=1)


def _interior_direction(gens: FloatArray) -> FloatArray:
    """Unit c with ``c·g > 0`` for every row g (a pointed cone's dual interior)."""
    unit = gens / np.linalg.norm(gens, axis=1)[:, None]
    c = unit.sum(axis=0)
    if np.linalg.norm(c) > 0 and (unit @ c).min() > 1e-6 * np.linalg.norm(c):
        return c / np.linalg.norm(c)
    d = gens.shape[1]
    res = linprog(
        np.r_[np.zeros(d), -1.0],
        A_ub=np.c_[-unit, np.ones(len(unit))],
        b_ub=np.zeros(len(unit)),
        bounds=[(-1.0, 1.0)] * d + [(None, 1.0)],
        method="highs",
    )
    if res.status != 0 or -res.fun <= 1e-9:
        raise GeometryError("qhull route: the homogenized cone is not pointed")
    c = res.x[:d]
    return c / np.linalg.norm(c)


def _candidates_qhull(v: VRep) -> tuple[FloatArray, FloatArray]:
    """Facets from qhull: homogenize, cut the cone with ``c·g = 1``, hull the cut."""
    gens = np.vstack(
        [np.c_[np.ones(len(v.points)), v.points], np.c_[np.zeros(len(v.rays)), v.rays]]
    )
    d = gens.shape[1]
    c = _interior_direction(gens)
    cut = gens / (gens @ c)[:, None]
    basis = np.linalg.svd(np.eye(d) - np.outer(c, c))[0][:, : d - 1]
    y = cut @ basis
    try:
        hull = ConvexHull(y)
    except QhullError as exc:
        raise GeometryError(f"qhull failed on {len(y)} generators: {exc}") from exc
    # hull facet n·y + o ≤ 0 on the cut ⇒ cone row (B n)·g + o (c·g) ≤ 0
    normals, offsets = hull.equations[:, :-1], hull.equations[:, -1]
    hom = normals @ basis.T + offsets[:, None] * c[None, :]
    # hom·(1, x) ≤ 0 ⇒ hom[1:]·x ≤ −hom[0]
    return hom[:, 1:], -hom[:, 0]


# --- cleaning -----------------------------------------------------------------------


def _masked_gram(mask: FloatArray, vectors: FloatArray) -> FloatArray:
    """(m, k, k) ``Σ_j mask[i, j] v_j v_jᵀ`` for mask (m, p) and vectors (p, k)."""
    return np.matmul((mask[:, :, None] * vectors[None]).transpose(0, 2, 1), vectors)


def _clean(a: FloatArray, summands: Sequence[VRep]) -> tuple[FloatArray, FloatArray]:
    """Keep the rows of ``a`` that are facets of ``Σ summands``; exact offsets."""
    k = summands[0].dim
    norms = np.linalg.norm(a, axis=1)
    a = a[norms > 1e-12] / norms[norms > 1e-12, None]
    if len(a) == 0:
        return np.zeros((0, k)), np.zeros(0)
    ok = np.ones(len(a), dtype=bool)
    h = np.zeros(len(a))
    scatter = np.zeros((len(a), k, k))
    for v in summands:
        vals = a @ v.points.T
        top = vals.max(axis=1)
        h += top
        if len(v.points) > 1:
            tight = (vals >= top[:, None] - TIGHT_TOLERANCE).astype(float)
            count = tight.sum(axis=1)
            mean = (tight @ v.points) / count[:, None]
            scatter += _masked_gram(tight, v.points)
            scatter -= count[:, None, None] * (mean[:, :, None] * mean[:, None, :])
        if len(v.rays):
            rv = a @ v.rays.T
            ok &= rv.max(axis=1) <= TIGHT_TOLERANCE
            scatter += _masked_gram((rv >= -TIGHT_TOLERANCE).astype(float), v.rays)
    a, h, scatter = a[ok], h[ok], scatter[ok]
    if len(a) == 0:
        return a, h
    eig = np.linalg.eigvalsh(scatter)
    face_dim = (eig > FACE_EIGEN_TOLERANCE).sum(axis=1)
    facet = face_dim == k - 1
    return merge_duplicate_rows(a[facet], h[facet])


Method = Literal["cdd", "qhull", "both"]


def hrep_from_vrep(vrep: VRep, method: Method = "cdd") -> HRep:
    """Irredundant H-representation (unit rows, facets only) of ``vrep``.

    ``method``: ``"cdd"`` (double description), ``"qhull"`` (independent route), or
    ``"both"`` (union of the two, guarding against a facet missed by one).
    """
    if method not in ("cdd", "qhull", "both"):
        raise GeometryError(f"method must be 'cdd', 'qhull' or 'both', got {method!r}")
    red = _reduce([vrep])
    v = red.summands[0]
    if v.dim == 0:
        return _lift(red, np.zeros((0, 0)), np.zeros(0))
    if v.dim == 1:
        cand = np.array([[1.0], [-1.0]])
    else:
        parts = []
        if method in ("cdd", "both"):
            parts.append(_candidates_cdd(v)[0])
        if method in ("qhull", "both"):
            parts.append(_candidates_qhull(v)[0])
        cand = np.vstack(parts)
    a_y, b_y = _clean(cand, [v])
    return _lift(red, a_y, b_y)


SumMethod = Literal["cayley", "naive"]


def minkowski_sum_hrep(vreps: Sequence[VRep], method: SumMethod = "cayley") -> HRep:
    """Irredundant H-representation of ``Σ_j vreps[j]``.

    ``"cayley"``: one cdd run on the Cayley embedding (points: Σ of the summands'
    counts, dimension n + s − 1). ``"naive"``: cdd on all sums of points (product of
    the counts), kept as the reference route.
    """
    if method == "naive":
        return hrep_from_vrep(minkowski_sum_vrep(vreps), method="cdd")
    if method != "cayley":
        raise GeometryError(f"method must be 'cayley' or 'naive', got {method!r}")
    red = _reduce(vreps)
    k = red.summands[0].dim
    if k == 0:
        return _lift(red, np.zeros((0, 0)), np.zeros(0))
    if k == 1:
        cand = np.array([[1.0], [-1.0]])
    else:
        cand = _candidates_cayley(red.summands)[0]
    a_y, b_y = _clean(cand, red.summands)
    return _lift(red, a_y, b_y)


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
        return linprog(
            np.r_[np.zeros(n), -1.0],
            A_ub=np.c_[a, norms],
            b_ub=b,
            bounds=[(None, None)] * n + [(None, cap)],
            method="highs",
        )

    res = solve(radius_cap)
    if res.status == 3 and radius_cap is None:  # unbounded radius
        res = solve(1.0)
        if res.status == 0:
            return res.x[:n], math.inf
    if res.status != 0:
        return np.zeros(n), -math.inf
    return res.x[:n], float(res.x[n])
