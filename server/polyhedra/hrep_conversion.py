"""Reliable H-representations of wrench polyhedra and of their Minkowski sums.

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

Public API: :func:`hrep_from_vrep`, :func:`minkowski_sum` (a sum of V-reps as an
H-rep), :func:`minkowski_sum_hrep`. Step 3 is
:mod:`server.polyhedra.facet_cleaning`; the representations are in
:mod:`server.polyhedra.wrench_polyhedra`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cdd
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from server.core.errors import GeometryError
from server.core.types import FloatArray
from server.polyhedra.facet_cleaning import clean_facets, dedupe_rows
from server.polyhedra.linear_programs import solve_lp
from server.polyhedra.wrench_polyhedra import HRep, VRep, minkowski_sum_vrep

RANK_TOLERANCE = 1e-9
"""Relative singular value below which a direction is dropped from an affine hull."""
QHULL_JOGGLE = "QJ"
"""Fallback when qhull's default merging (``Qx``: merges only at round-off level)
hits a precision error on near-degenerate input: joggle the input instead."""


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
    res = solve_lp(
        np.r_[np.zeros(d), -1.0],
        A_ub=np.c_[-unit, np.ones(len(unit))],
        b_ub=np.zeros(len(unit)),
        bounds=[(-1.0, 1.0)] * d + [(None, 1.0)],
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
    a_y, b_y = clean_facets(dedupe_rows(np.vstack(parts)), [v])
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
    a_y, b_y = clean_facets(dedupe_rows(np.vstack(parts)), summands)
    return _lift(red, a_y, b_y), generators


def minkowski_sum_hrep(vreps: Sequence[VRep], method: SumMethod = "robust") -> HRep:
    """H-representation of ``Σ_j vreps[j]`` (see :func:`minkowski_sum`)."""
    return minkowski_sum(vreps, method)[0]
