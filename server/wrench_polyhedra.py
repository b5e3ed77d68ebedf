"""Generic polyhedron machinery for wrench sets: H/V conversion and Minkowski sums.

A polyhedron is given either by generators (:class:`VRep`: points, rays, lines —
``conv(points) + cone(rays) + span(lines)``) or by inequalities (:class:`HRep`:
``A x ≤ b``). Everything here works in any dimension n (6 for wrenches).

Conversions are made reliable in four steps. pycddlib's floating-point double
description **silently drops facets** — measured here: on random yawed two-feet cones
it returned an incomplete H-representation (unbounded in some directions) in about
half the cases, degenerate or not — so it is never trusted alone.

1. **Reduce**: express the generators in an orthonormal basis of their affine hull
   modulo the lines, so the converter sees a full-dimensional pointed polyhedron;
   centre and scale the points to unit size and the rays to unit length.
2. **Candidates** from qhull (its default ``Qx`` merges only at round-off level; on a
   precision error, joggled input ``QJ``) on the generators cut by a hyperplane (rays
   only for a cone; homogenized points and rays otherwise). For a Minkowski sum: the
   extreme points of the sum, pruned summand by summand with qhull, and the facets
   of the last hull, united with cdd's rows for the Cayley embedding.
3. **Clean** every candidate with the generators, which are exact: normalize it,
   drop it if some ray leaves its halfspace, set its offset to the support function
   ``h(a) = Σ_j max a·v_j`` (so it touches the polyhedron), keep it only if the face
   it touches spans n − 1 dimensions (not a ridge or vertex); candidates that fail
   are *polished* (normal refitted to the generators near their face) and retried;
   merge rows whose unit normals agree to :data:`DUPLICATE_TOLERANCE`. Every kept row
   is a valid supporting facet: a wrong candidate can only be dropped.
4. **Lift** back to the original coordinates; an affine hull of dimension < n becomes
   pairs of opposite rows (equalities).

Resolution: facets thinner than ~1e-6 of the polyhedron's size (slivers of
near-degenerate stances) are below what float64 resolves and may be dropped or
merged, enlarging the set by about that much (see :data:`FACE_EIGEN_TOLERANCE`).

Public API: :class:`VRep`, :class:`HRep`, :func:`normalize_rows`,
:func:`merge_duplicate_rows`, :func:`support_function`, :func:`hrep_from_vrep`,
:func:`minkowski_sum_vrep`, :func:`minkowski_sum`, :func:`minkowski_sum_hrep`,
:func:`vrep_from_hrep`, :func:`chebyshev_center`.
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
face, once the face's normal is polished."""
POLISH_LADDER = (1e-7, 1e-8, 1e-9)
"""Slacks under which a generator counts toward a candidate's face before polishing,
tried in turn: qhull's joggled normals are tilted by up to ~1e-8 on thin facets, and
on near-degenerate stances a wide band blurs neighbouring facets together."""
FACE_EIGEN_TOLERANCE = 1e-12
"""Eigenvalue of a face's scatter matrix (scaled units², accurate to ~1e-15) above
which the face spans a direction: faces thinner than 1e-6 of the polyhedron size
count as flat. Such a sliver facet of a near-degenerate stance is dropped, which can
enlarge the set by about its width — the fast GIWC keeps a margin for it."""
DUPLICATE_TOLERANCE = 1e-7
"""Max-norm distance between unit normals under which two rows count as one face;
the tighter offset is kept. Facets of a near-degenerate stance closer than this
(feet yawed by < 1e-7 rad relative to each other) become one, which can enlarge the
set by ~1e-7 |x| — covered by the fast GIWC's margin."""
CLEAN_CHUNK = 2048
"""Candidates polished per batch; pieces of facets already found are skipped."""
QHULL_JOGGLE = "QJ"
"""Fallback when qhull's default merging (``Qx``: merges only at round-off level)
hits a precision error on near-degenerate input: joggle the input instead."""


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
    if len(a) == 0:
        return a, b
    # exact copies first (cheap), keeping the tightest offset of each
    order = np.argsort(b, kind="stable")
    keep = np.sort(order[_first_of_equal_rows(np.round(a[order], 12))])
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
    if spanned.shape[1] == n:  # full-dimensional: no equalities
        equalities = np.zeros((n, 0))
    elif spanned.shape[1] == 0:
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


def _candidates_cdd(v: VRep) -> FloatArray:
    rows = np.vstack(
        [np.c_[np.ones(len(v.points)), v.points], np.c_[np.zeros(len(v.rays)), v.rays]]
    )
    return _cdd_hrep(rows)[0]


def _candidates_cayley(summands: Sequence[VRep]) -> FloatArray:
    """Facet normals of ``Σ_j P_j`` from cdd on the Cayley embedding.

    ``C = conv ∪_j ({e_j} × P_j)`` with λ ∈ R^{s−1} the simplex coordinates; then
    ``Σ_j P_j = s · (C ∩ {λ = 1/s})``, so each facet row of C restricted to the slice
    gives a candidate normal (its offset comes from the support function later).
    """
    s = len(summands)
    if s == 1:
        return _candidates_cdd(summands[0])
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
    a_full, _ = _cdd_hrep(np.vstack(blocks))
    return a_full[:, s - 1 :]


def _interior_direction(gens: FloatArray) -> FloatArray:
    """Unit c with ``c·g > 0`` for every row g (a pointed cone's dual interior)."""
    unit = gens / np.linalg.norm(gens, axis=1)[:, None]
    c = unit.sum(axis=0)
    norm = float(np.linalg.norm(c))
    if norm > 0 and (unit @ c).min() > 1e-3 * norm:
        return c / norm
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


def _homogenized(v: VRep) -> FloatArray:
    """Generator rows ``(1, p)`` for the points and ``(0, r)`` for the rays."""
    return np.vstack(
        [np.c_[np.ones(len(v.points)), v.points], np.c_[np.zeros(len(v.rays)), v.rays]]
    )


def _cut_hull(gens: FloatArray) -> tuple[ConvexHull, FloatArray, FloatArray]:
    """qhull of a pointed cone's generators cut by ``c·g = 1``, in a basis of c⊥."""
    d = gens.shape[1]
    c = _interior_direction(gens)
    cut = gens / (gens @ c)[:, None]
    basis = np.linalg.svd(np.eye(d) - np.outer(c, c))[0][:, : d - 1]
    try:
        hull = ConvexHull(cut @ basis)
    except QhullError:
        try:  # precision trouble on near-degenerate input: joggle instead of merging
            hull = ConvexHull(cut @ basis, qhull_options=QHULL_JOGGLE)
        except QhullError as exc:
            first = str(exc).splitlines()[0] if str(exc) else "error"
            raise GeometryError(
                f"qhull failed on {len(gens)} generators: {first}"
            ) from exc
    return hull, c, basis


def _cone_rows(hull: ConvexHull, c: FloatArray, basis: FloatArray) -> FloatArray:
    """Cone rows ``a·g ≤ 0`` from the cut's facets ``n·y + o ≤ 0``: a = B n + o c."""
    return hull.equations[:, :-1] @ basis.T + hull.equations[:, -1:] * c[None, :]


def _candidates_qhull(v: VRep) -> FloatArray:
    """Candidate facet normals of ``v`` (reduced coordinates) from qhull."""
    k = v.dim
    if len(v.points) == 1 and len(v.rays) and np.allclose(v.points, 0.0):
        if k <= 2:  # the cut of a cone in R² is a segment: normals ⟂ each ray
            perp = np.c_[-v.rays[:, 1], v.rays[:, 0]] if k == 2 else v.rays
            return np.vstack([perp, -perp])
        hull, c, basis = _cut_hull(v.rays)
        return _cone_rows(hull, c, basis)
    if k == 1:
        return np.array([[1.0], [-1.0]])
    hom = _cone_rows(*_cut_hull(_homogenized(v)))
    return hom[:, 1:]  # hom·(1, x) ≤ 0 ⇒ hom[1:]·x ≤ −hom[0]; offset recomputed


def _qhull_pruned(v: VRep) -> tuple[VRep, FloatArray | None]:
    """The vertices and extreme rays of ``v`` (k ≥ 2) and its candidate normals.

    A summand of lower dimension (e.g. a point contact) is returned unpruned.
    """
    gens = _homogenized(v)
    if np.linalg.matrix_rank(gens, tol=RANK_TOLERANCE) < v.dim + 1:
        return v, None
    hull, c, basis = _cut_hull(gens)
    keep = np.zeros(len(v.points) + len(v.rays), dtype=bool)
    keep[hull.vertices] = True
    n_pts = len(v.points)
    if not np.any(keep[:n_pts]):  # the polyhedron always has a vertex
        keep[int(np.argmin(v.points @ c[1:]))] = True
    pruned = VRep(v.points[keep[:n_pts]], v.rays[keep[n_pts:]])
    return pruned, _cone_rows(hull, c, basis)[:, 1:]


def _first_of_equal_rows(keys: FloatArray) -> npt.NDArray[np.intp]:
    """Sorted indices of the first occurrence of each distinct row of ``keys``."""
    keys = np.ascontiguousarray(keys + 0.0)  # + 0.0 turns −0.0 into 0.0
    flat = keys.view(np.dtype((np.void, keys.dtype.itemsize * keys.shape[1])))
    _, first = np.unique(flat.ravel(), return_index=True)
    return np.sort(first)


def _dedupe(a: FloatArray) -> FloatArray:
    """Unit rows without near-exact copies (qhull's triangulation pieces)."""
    norms = np.linalg.norm(a, axis=1)
    a = a[norms > 1e-12] / norms[norms > 1e-12, None]
    return a[_first_of_equal_rows(np.round(a, 10))] if len(a) else a


def _masked_gram(mask: FloatArray, vectors: FloatArray) -> FloatArray:
    """(m, k, k) ``Σ_j mask[i, j] v_j v_jᵀ`` for mask (m, p) and vectors (p, k)."""
    return np.matmul((mask[:, :, None] * vectors[None]).transpose(0, 2, 1), vectors)


def _faces(
    a: FloatArray, summands: Sequence[VRep], tolerance: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Support h (m,), scatter (m, k, k) of the face each unit row touches (the
    generators within ``tolerance`` of it) and the largest ``a·r`` over rays (m,)."""
    k = summands[0].dim
    h = np.zeros(len(a))
    ray_max = np.full(len(a), -np.inf)
    scatter = np.zeros((len(a), k, k))
    for v in summands:
        vals = a @ v.points.T
        top = vals.max(axis=1)
        h += top
        if len(v.points) > 1:
            tight = (vals >= top[:, None] - tolerance).astype(float)
            count = tight.sum(axis=1)
            mean = (tight @ v.points) / count[:, None]
            scatter += _masked_gram(tight, v.points)
            scatter -= count[:, None, None] * (mean[:, :, None] * mean[:, None, :])
        if len(v.rays):
            rv = a @ v.rays.T
            ray_max = np.maximum(ray_max, rv.max(axis=1))
            scatter += _masked_gram((rv >= -tolerance).astype(float), v.rays)
    return h, scatter, ray_max


def _clean(a: FloatArray, summands: Sequence[VRep]) -> tuple[FloatArray, FloatArray]:
    """The facets of ``Σ summands`` among the candidate normals ``a``.

    1. *Verify*: offset = support function; keep the row if no ray leaves it and the
       generators within TIGHT_TOLERANCE span k − 1 dimensions. Candidates within
       1e-6 of an accepted facet are its pieces and are done.
    2. *Polish* the others: the generators within a slack of the candidate's face
       determine the facet; its normal is the null direction of their scatter (the
       pieces of one facet from qhull's joggle all get the same, exact normal);
       verify it. The slacks of :data:`POLISH_LADDER` are tried from wide to narrow
       (near-degenerate facets blur together in a wide band).
    3. Merge duplicates (:data:`DUPLICATE_TOLERANCE`).
    """
    k = summands[0].dim
    norms = np.linalg.norm(a, axis=1)
    a = a[norms > 1e-12] / norms[norms > 1e-12, None]
    if len(a) == 0 or k == 1:
        h = support_function(summands, a) if len(a) else np.zeros(0)
        ok = np.isfinite(h)
        return merge_duplicate_rows(a[ok], h[ok])
    # rows that already are facets (qhull's merged facets are exact to round-off)
    v_a, v_b = _verified(a, summands)
    accepted_a, accepted_b = [v_a], [v_b]
    if len(v_a):
        a = a[(a @ v_a.T).max(axis=1) < 1.0 - 0.5 * 1e-6**2]
    for tolerance in POLISH_LADDER:
        failed = []
        while len(a):
            chunk, a = a[:CLEAN_CHUNK], a[CLEAN_CHUNK:]
            p_a, p_b = _polished(chunk, summands, tolerance)
            failed.append(chunk)  # all but the pieces of accepted facets go on
            if len(p_a):  # candidates near an accepted facet are its pieces
                accepted_a.append(p_a)
                accepted_b.append(p_b)
                a = a[(a @ p_a.T).max(axis=1) < 1.0 - 0.5 * 1e-6**2]
                failed = [
                    f[(f @ p_a.T).max(axis=1) < 1.0 - 0.5 * 1e-6**2] for f in failed
                ]
        a = np.vstack(failed) if failed else a
    return merge_duplicate_rows(np.vstack(accepted_a), np.concatenate(accepted_b))


def _polished(
    a: FloatArray, summands: Sequence[VRep], tolerance: float
) -> tuple[FloatArray, FloatArray]:
    """Polish (step 1) and verify (step 2) candidates: the facets found."""
    _, scatter, ray_max = _faces(a, summands, tolerance)
    eig, vec = np.linalg.eigh(scatter)
    null = vec[:, :, 0] * np.sign(np.einsum("mk,mk->m", vec[:, :, 0], a))[:, None]
    spans = (ray_max <= tolerance) & (eig[:, 1] > FACE_EIGEN_TOLERANCE)
    return _verified(_dedupe(null[spans]), summands)


def _verified(a: FloatArray, summands: Sequence[VRep]) -> tuple[FloatArray, FloatArray]:
    """Rows of ``a`` that are facets (step 2 of :func:`_clean`), with exact offsets."""
    if len(a) == 0:
        return a, np.zeros(0)
    h, scatter, ray_max = _faces(a, summands, TIGHT_TOLERANCE)
    # the face spans k − 1 dimensions ⟺ scatter + a aᵀ (a is its null direction)
    # has all eigenvalues above the tolerance
    spans = _positive_definite(
        scatter + a[:, :, None] * a[:, None, :], FACE_EIGEN_TOLERANCE
    )
    facet = spans & (ray_max <= TIGHT_TOLERANCE)
    return a[facet], h[facet]


def _positive_definite(m: FloatArray, tolerance: float) -> npt.NDArray[np.bool_]:
    """(n,) whether each symmetric matrix of ``m`` (n, k, k) has λ_min > tolerance.

    Cholesky of ``m − tolerance·I`` for the whole batch at once (numpy's raises on
    the first failure): it succeeds exactly when the shifted matrix is positive
    definite. Several times cheaper than batched eigenvalues for 6 × 6 matrices.
    """
    work = m - tolerance * np.eye(m.shape[1])
    ok = np.ones(len(m), dtype=bool)
    for j in range(m.shape[1]):
        pivot = work[:, j, j]
        ok &= pivot > 0.0
        safe = np.where(pivot > 0.0, pivot, 1.0)
        col = work[:, j + 1 :, j] / safe[:, None]
        work[:, j + 1 :, j + 1 :] -= col[:, :, None] * work[:, None, j, j + 1 :]
    return ok


Method = Literal["qhull", "cdd", "both"]


def hrep_from_vrep(vrep: VRep, method: Method = "qhull") -> HRep:
    """Irredundant H-representation (unit rows, facets only) of ``vrep``.

    ``method``: ``"qhull"`` (the robust default), ``"cdd"`` (float double
    description: may miss facets — kept for comparison), or ``"both"`` (union).
    """
    if method not in ("cdd", "qhull", "both"):
        raise GeometryError(f"method must be 'qhull', 'cdd' or 'both', got {method!r}")
    red = _reduce([vrep])
    v = red.summands[0]
    if v.dim == 0:
        return _lift(red, np.zeros((0, 0)), np.zeros(0))
    parts = []
    if method in ("qhull", "both"):
        parts.append(_candidates_qhull(v))
    if method in ("cdd", "both") and v.dim > 1:
        try:
            parts.append(_candidates_cdd(v))
        except RuntimeError as exc:
            if method == "cdd":
                raise GeometryError(f"cdd failed: {exc}") from None
    if not parts:
        parts.append(np.vstack([np.eye(v.dim), -np.eye(v.dim)]))
    a_y, b_y = _clean(_dedupe(np.vstack(parts)), [v])
    return _lift(red, a_y, b_y)


SumMethod = Literal["robust", "cayley", "naive"]


def minkowski_sum(
    vreps: Sequence[VRep], method: SumMethod = "robust"
) -> tuple[HRep, VRep | None]:
    """Irredundant H-representation of ``Σ_j vreps[j]`` and, for ``"robust"``, its
    extreme generators.

    ``"robust"``: the extreme points of the sum pruned summand by summand with qhull
    (candidates: the products of the pruned points, so the cost grows with the number
    of vertices of the sum — seconds for 3 contacts, a minute for 4), facets from the
    final qhull united with cdd's Cayley-embedding rows. ``"cayley"``: cdd on the
    Cayley embedding alone (one run in dimension n + s − 1; may miss facets).
    ``"naive"``: cdd on all sums of points (product of the counts), the textbook route.
    """
    if method == "naive":
        return hrep_from_vrep(minkowski_sum_vrep(vreps), method="cdd"), None
    if method not in ("robust", "cayley"):
        raise GeometryError(
            f"method must be 'robust', 'cayley' or 'naive', got {method!r}"
        )
    red = _reduce(vreps)
    summands = red.summands
    k = summands[0].dim
    if k == 0:
        return _lift(red, np.zeros((0, 0)), np.zeros(0)), None
    parts = []
    generators = None
    if method == "robust":
        if k == 1:
            parts.append(np.array([[1.0], [-1.0]]))
            total = minkowski_sum_vrep(summands)
        else:
            total, rows = _qhull_pruned(summands[0])
            for v in summands[1:]:
                total, rows = _qhull_pruned(minkowski_sum_vrep([total, v]))
            if rows is None:  # reduced coordinates make the sum full-dimensional
                raise GeometryError("the Minkowski sum is not full-dimensional")
            parts.append(rows)
        generators = VRep(
            (total.points * red.scale) @ red.basis.T + red.origin,
            total.rays @ red.basis.T,
            red.lines.T,
        )
    try:
        if k > 1:
            parts.append(_candidates_cayley(summands))
    except RuntimeError:
        if method == "cayley":
            raise GeometryError("cdd failed on the Cayley embedding") from None
    a_y, b_y = _clean(_dedupe(np.vstack(parts)), summands)
    return _lift(red, a_y, b_y), generators


def minkowski_sum_hrep(vreps: Sequence[VRep], method: SumMethod = "robust") -> HRep:
    """H-representation of ``Σ_j vreps[j]`` (see :func:`minkowski_sum`)."""
    return minkowski_sum(vreps, method)[0]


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
