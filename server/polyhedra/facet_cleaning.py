"""Step 3 of the H-representation conversion: keep only verified facets.

Candidate facet normals (from qhull or cdd, :mod:`server.polyhedra.hrep_conversion`) are
cleaned with the generators, which are exact: each is normalized and dropped if a
ray leaves its halfspace; its offset becomes the support function (so it touches
the polyhedron); it is kept only if the face it touches spans n − 1 dimensions (a
shifted-Cholesky test on the face's Gram matrix, batched). Candidates that fail are
polished — the normal refitted to the generators near their face — and retried.
A wrong candidate can only be dropped, never kept.

Public API: :func:`clean_facets`, :func:`dedupe_rows`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from server.core.types import FloatArray
from server.polyhedra.wrench_polyhedra import (
    VRep,
    first_of_equal_rows,
    merge_duplicate_rows,
    support_function,
)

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
CLEAN_CHUNK = 2048
"""Candidates polished per batch; pieces of facets already found are skipped."""


def dedupe_rows(a: FloatArray) -> FloatArray:
    """Unit rows without near-exact copies (qhull's triangulation pieces)."""
    norms = np.linalg.norm(a, axis=1)
    a = a[norms > 1e-12] / norms[norms > 1e-12, None]
    return a[first_of_equal_rows(np.round(a, 10))] if len(a) else a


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


def clean_facets(
    a: FloatArray, summands: Sequence[VRep]
) -> tuple[FloatArray, FloatArray]:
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
    return _verified(dedupe_rows(null[spans]), summands)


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
