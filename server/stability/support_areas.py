"""Support areas and GIWC slices, for display and teaching.

All polygons are returned as (k, 2) arrays of vertices in counter-clockwise order
(an empty (0, 2) array when the area is empty); meshes as watertight
``trimesh.Trimesh`` (None when the slice is empty or flat).

* :func:`support_polygon` — the classical support polygon: convex hull of the sole
  corners of the contacts whose normal is within ``max_tilt`` of vertical, projected
  on the ground.
* :func:`static_com_polygon` — CoM positions (x_c, y_c) in static equilibrium under
  the current interaction wrenches: ``{c : d_i(c) > 0 ∀i}`` of a
  :class:`BalancePotential`, a halfplane intersection. Exact for an
  exact GIWC, a conservative subset for the fast one.
* :func:`zmp_support_area` — **definition used here** (Caron, Pham & Nakamura, T-RO
  2017, with interaction wrenches added): the CoM is at a given position and the
  angular momentum about it is constant; over every CoM acceleration c̈ for which the
  balancing wrench ``w_bal = −w_int + m (c̈ − g0, c × (c̈ − g0))`` lies in the GIWC, the
  set of ZMPs of ``w_bal`` on the plane z = h (the point where its moment is
  vertical, :mod:`server.stability.wrenches`). The static ZMP (c̈ = 0) is one
  point of it. The feasible c̈ form a 3-D polyhedron; the ZMP is a
  linear-fractional map of c̈, so the area is the convex hull of the images of its
  vertices and rays. Unbounded areas are clipped to a box (``box_half_size``
  around the CoM) by linear constraints on c̈.
* :func:`force_slice_mesh` / :func:`moment_slice_mesh` — the 3-D slices of the GIWC
  at a fixed moment (at a stated point) or a fixed force, clipped to an axis-aligned
  box centred at zero (``box_half_size``, stated in the call).
* :func:`potential_grid` — H on a CoM grid for level sets (+inf outside).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, cKDTree

from server.core.errors import GeometryError
from server.core.types import FloatArray
from server.polyhedra.wrench_polyhedra import HRep, chebyshev_center, vrep_from_hrep
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact
from server.stability.giwc import Giwc
from server.stability.wrenches import move_moment_point, skew, zmp_numerator_rows
from server.stability.wrenches import zmp_of_wrench as zmp_of_wrench  # re-exported

MIN_RADIUS = 1e-9
"""Chebyshev radius (relative to the box size) under which a set counts as empty."""


def _empty() -> FloatArray:
    return np.zeros((0, 2))


def _hull_2d(points: FloatArray) -> FloatArray:
    """Counter-clockwise convex hull vertices of 2-D points; (0, 2) if degenerate."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(points) < 3:
        return _empty()
    try:
        hull = ConvexHull(points)
    except QhullError:
        return _empty()
    ring = points[hull.vertices]  # qhull orders 2-D hull vertices counter-clockwise
    # drop vertices on a straight edge (qhull may keep them within round-off)
    prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
    e1, e2 = ring - prev, nxt - ring
    cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ring = ring[cross > 1e-12 * scale]
    return ring if len(ring) >= 3 else _empty()


def support_polygon(
    contacts: Sequence[Contact], max_tilt: float = math.radians(15.0)
) -> FloatArray:
    """(k, 2) classical support polygon [m]: hull of the ground contacts' corners.

    A contact counts as a ground contact when its normal is within ``max_tilt``
    [rad] of the vertical (z up). Point contacts contribute their position.
    """
    cos_tilt = math.cos(max_tilt)
    corners = [c.corners_world[:, :2] for c in contacts if c.normal[2] >= cos_tilt]
    if not corners:
        return _empty()
    return _hull_2d(np.vstack(corners))


def _polygon_from_halfplanes(
    a: FloatArray, b: FloatArray, centre: FloatArray, box_half_size: float
) -> FloatArray:
    """Vertices of ``{x : a x ≤ b}`` ∩ box(centre, half size), counter-clockwise."""
    box_a = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    box_b = box_a @ centre + box_half_size
    a_all = np.vstack([a, box_a])
    b_all = np.concatenate([b, box_b])
    x0, radius = chebyshev_center(a_all, b_all)
    if not radius > MIN_RADIUS * box_half_size:
        return _empty()
    norms = np.linalg.norm(a_all, axis=1)
    keep = norms > 0
    halfspaces = np.c_[a_all[keep], -b_all[keep]]
    try:
        hs = HalfspaceIntersection(halfspaces, x0)
    except QhullError:
        return _empty()
    return _hull_2d(hs.intersections)


def static_com_polygon(
    potential: BalancePotential, box_half_size: float = 10.0
) -> FloatArray:
    """(k, 2) CoM positions [m] with all d_i > 0 under the current interactions.

    Clipped to a square of half size ``box_half_size`` [m] around the GIWC reference
    point (only reached when the region is unbounded).
    """
    centre = potential.giwc.reference_point[:2]
    # d0 + G c ≥ 0  ⇔  −G c ≤ d0
    return _polygon_from_halfplanes(
        -potential.slopes, potential.offsets, centre, box_half_size
    )


def zmp_support_area(
    potential: BalancePotential,
    com: npt.ArrayLike,
    plane_height: float = 0.0,
    box_half_size: float = 10.0,
) -> FloatArray:
    """(k, 2) ZMP support area [m] on the plane z = ``plane_height`` (module doc).

    Args:
        potential: GIWC, mass and current interaction wrenches.
        com: (3,) CoM position [m].
        plane_height: h [m].
        box_half_size: the area is clipped to this square around the CoM [m].
    """
    com = np.asarray(com, dtype=float)
    giwc = potential.giwc
    mass = potential.mass
    w_int = potential.interaction_wrench_at_origin
    # w_bal(a) = −w_int + K a, a = c̈ − g0 [m/s²]
    k_map = mass * np.vstack([np.eye(3), skew(com)])
    n_mat = giwc.normalization
    rows_a = giwc.A @ n_mat @ k_map
    rows_b = giwc.b + giwc.A @ n_mat @ w_int
    # ZMP numerators and denominator, affine in a: value = M a + m0
    sel = zmp_numerator_rows(plane_height)  # (h f_x − τ_y, h f_y + τ_x)
    num_m, num_0 = sel @ k_map, -(sel @ w_int)
    den_m, den_0 = k_map[2], -w_int[2]
    lo = com[:2] - box_half_size
    hi = com[:2] + box_half_size
    extra_a, extra_b = [], []
    for axis in range(2):
        # num ≤ hi f_z  and  lo f_z ≤ num
        extra_a.append(num_m[axis] - hi[axis] * den_m)
        extra_b.append(hi[axis] * den_0 - num_0[axis])
        extra_a.append(lo[axis] * den_m - num_m[axis])
        extra_b.append(num_0[axis] - lo[axis] * den_0)
    weight = potential.weight
    extra_a.append(-den_m)  # f_z ≥ 1e-6 m g: the ZMP is defined
    extra_b.append(den_0 - 1e-6 * weight)
    poly = HRep(np.vstack([rows_a, extra_a]), np.concatenate([rows_b, extra_b]))
    _, radius = chebyshev_center(poly.A, poly.b)
    if not radius > 1e-9:
        return _empty()
    try:
        gens = vrep_from_hrep(poly)
    except GeometryError:
        return _empty()
    pts = []
    for a in gens.points:
        pts.append((num_m @ a + num_0) / (den_m @ a + den_0))
    for r in gens.rays:
        den = den_m @ r
        if den > 1e-9 * np.linalg.norm(r) * np.linalg.norm(den_m):
            pts.append((num_m @ r) / den)
    return _hull_2d(np.array(pts))


def _merge_close_points(points: FloatArray, tolerance: float) -> FloatArray:
    """Points with every cluster closer than ``tolerance`` replaced by its first."""
    tree = cKDTree(points)
    drop = np.zeros(len(points), dtype=bool)
    for i, j in sorted(tree.query_pairs(tolerance)):
        if not drop[i]:
            drop[j] = True
    return points[~drop]


def _slice_mesh(hrep: HRep, box_half_size: float) -> trimesh.Trimesh | None:
    box_a = np.vstack([np.eye(3), -np.eye(3)])
    a = np.vstack([hrep.A, box_a])
    b = np.concatenate([hrep.b, np.full(6, box_half_size)])
    x0, radius = chebyshev_center(a, b)
    if not radius > MIN_RADIUS * box_half_size:
        return None
    norms = np.linalg.norm(a, axis=1)
    keep = norms > 1e-12
    try:
        hs = HalfspaceIntersection(np.c_[a[keep], -b[keep]], x0)
        # several planes through one vertex give near-copies of it, which make
        # qhull emit slivers: merge them first
        mesh = trimesh.convex.convex_hull(
            _merge_close_points(hs.intersections, 1e-9 * box_half_size)
        )
    except QhullError:
        return None
    return mesh if mesh.is_watertight and mesh.volume > 0 else None


def force_slice_mesh(
    giwc: Giwc,
    moment: npt.ArrayLike,
    moment_point: npt.ArrayLike | None = None,
    box_half_size: float = 3000.0,
) -> trimesh.Trimesh | None:
    """Forces f [N] with ``(f, moment at moment_point)`` in the GIWC, as a mesh.

    Args:
        moment: (3,) fixed moment [N·m] about ``moment_point`` (default: the GIWC
            reference point).
        box_half_size: clip box ``|f_j| ≤ box_half_size`` [N].
    """
    point = giwc.reference_point if moment_point is None else np.asarray(moment_point)
    tau = np.asarray(moment, dtype=float)
    length = giwc.characteristic_length
    a_f, a_t = giwc.A[:, :3], giwc.A[:, 3:]
    # τ_r = τ_p + (p − r) × f
    lever = skew(np.asarray(point, dtype=float) - giwc.reference_point)
    rows = a_f + a_t @ lever / length
    rhs = giwc.b - a_t @ tau / length
    return _slice_mesh(HRep(rows, rhs), box_half_size)


def moment_slice_mesh(
    giwc: Giwc,
    force: npt.ArrayLike,
    moment_point: npt.ArrayLike | None = None,
    box_half_size: float = 1000.0,
) -> trimesh.Trimesh | None:
    """Moments τ [N·m] about ``moment_point`` with ``(force, τ)`` in the GIWC.

    Args:
        force: (3,) fixed force [N].
        moment_point: default: the GIWC reference point.
        box_half_size: clip box ``|τ_j| ≤ box_half_size`` [N·m].
    """
    point = giwc.reference_point if moment_point is None else np.asarray(moment_point)
    f = np.asarray(force, dtype=float)
    length = giwc.characteristic_length
    a_f, a_t = giwc.A[:, :3], giwc.A[:, 3:]
    # τ_r = τ_p + (p − r) × f: the moment of f at p about r
    shift = move_moment_point(np.r_[f, 0.0, 0.0, 0.0], point, giwc.reference_point)[3:]
    rows = a_t / length
    rhs = giwc.b - a_f @ f - a_t @ shift / length
    return _slice_mesh(HRep(rows, rhs), box_half_size)


def potential_grid(
    potential: BalancePotential, xs: npt.ArrayLike, ys: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """H on the grid ``xs`` (nx,) × ``ys`` (ny,) [m] → (xs, ys, values (ny, nx)).

    values[j, i] = H(xs[i], ys[j]) [1/N], +inf where some d_i ≤ 0.
    """
    xs = np.asarray(xs, dtype=float)
    ys = np.asarray(ys, dtype=float)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.c_[gx.ravel(), gy.ravel()]
    d = potential.offsets[None, :] + pts @ potential.slopes.T
    inside = np.all(d > 0.0, axis=1)
    values = np.full(len(pts), np.inf)
    values[inside] = (1.0 / d[inside]) @ potential.giwc.potential_weights
    return xs, ys, values.reshape(gx.shape)
