"""The CoM region of static equilibrium by LP projection — with actuation, the
*feasible region* (beyond the paper).

The CoM positions (x_c, y_c) at which per-contact wrenches inside their sets
balance gravity and the interaction wrench form a convex polygon: the projection on
(x_c, y_c) of the polyhedron of (F_1 … F_k, x_c, y_c) satisfying

    Σ_k X_k F_k = (0, 0, m g, m g y_c, −m g x_c, 0) − w_int        (Newton–Euler)
    A_k F_k ≤ b_k                                                  (eq. 6, and A2)

with X_k the contact-to-world adjoint at the origin (the same LP as
:func:`server.stability.equilibrium_lp.static_equilibrium_lp`, with the CoM as two
more variables: it enters linearly). With only the contact sets (eq. 6) this is the
static-equilibrium region that :func:`server.stability.support_areas.static_com_polygon`
draws from the exact GIWC; with each contact's actuation set (eq. A2) it is the
**feasible region** of the robot at its current posture — the joints' Jacobians
and gravity torques are those of the posture the sets were built at (a CoM that
moves far changes them; the region is recomputed as the robot moves).

**Iterative projection** (Bretl & Lall, IEEE T-RO 2008): the support point of the
polygon in a direction d is one LP (maximize d·c). Start from four directions; for
each edge of the polygon of the support points found so far, ask the LP in the
edge's outward normal; a point beyond the edge by more than ``tolerance`` is a new
vertex, else the edge is exact. The result is inside the true region and every
edge is within ``tolerance`` of it (the LPs' own tolerance aside). Cost: one LP
(HiGHS, ~2–5 ms for two or three contacts) per vertex and per confirmed edge.

Public API: :func:`com_feasible_region` → :class:`FeasibleRegion`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.core.constants import STANDARD_GRAVITY
from server.core.errors import GeometryError
from server.core.types import FloatArray
from server.polyhedra.linear_programs import solve_lp
from server.stability.contact_model import Contact

DEFAULT_TOLERANCE = 1e-3
"""[m] how far an edge may lie inside the true region."""
MAX_LPS = 80
"""LPs per region at most (a polygon of ~40 vertices)."""


@dataclass(frozen=True)
class FeasibleRegion:
    """The CoM polygon (counter-clockwise, (0, 2) when empty) and its cost."""

    polygon: FloatArray
    """(k, 2) vertices [m]."""
    lps: int
    """Linear programs solved."""
    converged: bool
    """Every edge was confirmed within the tolerance (False: MAX_LPS reached)."""

    @property
    def empty(self) -> bool:
        return len(self.polygon) < 3

    @property
    def area(self) -> float:
        """[m²]"""
        if self.empty:
            return 0.0
        x, y = self.polygon[:, 0], self.polygon[:, 1]
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


class _Projection:
    """The LP of the module docstring for one stance, reused per direction."""

    def __init__(
        self,
        contacts: Sequence[Contact],
        mass: float,
        interaction_wrench: npt.ArrayLike | None,
        gravity: float,
        box_half_size: float,
    ) -> None:
        if not contacts:
            raise GeometryError("the feasible region needs at least one contact")
        weight = mass * gravity
        if not (math.isfinite(weight) and weight > 0.0):
            raise GeometryError(f"mass × gravity must be > 0, got {weight}")
        k = len(contacts)
        w_int = (
            np.zeros(6)
            if interaction_wrench is None
            else np.asarray(interaction_wrench, dtype=float).reshape(6)
        )
        # forces in units of the weight: every LP is O(1) whatever the mass
        self.n = 6 * k + 2
        a_eq = np.zeros((6, self.n))
        a_eq[:, : 6 * k] = np.hstack([c.wrench_to_world() for c in contacts])
        a_eq[4, 6 * k] = 1.0  # −(−W x_c) moved left, in units of W
        a_eq[3, 6 * k + 1] = -1.0  # −(W y_c)
        self.a_eq = a_eq
        self.b_eq = (np.array([0.0, 0.0, weight, 0.0, 0.0, 0.0]) - w_int) / weight
        blocks = [c.hrep_local for c in contacts]
        rows = sum(len(b) for _, b in blocks)
        a_ub = np.zeros((rows, self.n))
        b_ub = np.zeros(rows)
        r = 0
        for i, (a_i, b_i) in enumerate(blocks):
            a_ub[r : r + len(b_i), 6 * i : 6 * i + 6] = a_i
            b_ub[r : r + len(b_i)] = b_i / weight
            r += len(b_i)
        self.a_ub, self.b_ub = a_ub, b_ub
        centre = np.mean([c.position[:2] for c in contacts], axis=0)
        self.bounds = [(None, None)] * (6 * k) + [
            (float(centre[0] - box_half_size), float(centre[0] + box_half_size)),
            (float(centre[1] - box_half_size), float(centre[1] + box_half_size)),
        ]
        self.lps = 0

    def support(self, direction: FloatArray) -> FloatArray | None:
        """The region's point farthest along ``direction`` (2,), None if empty."""
        cost = np.zeros(self.n)
        cost[-2:] = -direction
        self.lps += 1
        res = solve_lp(
            cost,
            A_ub=self.a_ub,
            b_ub=self.b_ub,
            A_eq=self.a_eq,
            b_eq=self.b_eq,
            bounds=self.bounds,
        )
        if res.status == 2:
            return None
        if res.status != 0:
            raise GeometryError(f"feasible-region LP failed: {res.message}")
        return np.asarray(res.x[-2:], dtype=float)


def com_feasible_region(
    contacts: Sequence[Contact],
    mass: float,
    interaction_wrench: npt.ArrayLike | None = None,
    gravity: float = STANDARD_GRAVITY,
    tolerance: float = DEFAULT_TOLERANCE,
    box_half_size: float = 3.0,
    max_lps: int = MAX_LPS,
) -> FeasibleRegion:
    """CoM positions [m] in static equilibrium with every contact in its set.

    Args:
        contacts: balancing contacts; those with ``actuation_rows`` count their
            limbs' limits (the feasible region), the others eq. (6) only.
        mass: [kg]; gravity: g [m/s²], gravity is (0, 0, −g).
        interaction_wrench: (6,) total interaction wrench on the robot at the world
            origin [N, N·m] (:func:`interaction_wrench_at_origin`).
        tolerance: [m] edges within this of the true region (module docstring).
        box_half_size: [m] the CoM is searched within this square around the
            contacts' centroid (reached only by an unbounded region).
    """
    if not (math.isfinite(tolerance) and tolerance > 0.0):
        raise GeometryError(f"tolerance must be > 0 m, got {tolerance}")
    lp = _Projection(contacts, mass, interaction_wrench, gravity, box_half_size)
    found: list[FloatArray] = []
    for d in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)):
        p = lp.support(np.array(d))
        if p is None:
            return FeasibleRegion(np.zeros((0, 2)), lp.lps, True)
        found.append(p)
    confirmed: set[tuple[float, ...]] = set()
    while lp.lps < max_lps:
        ring = _hull(np.array(found))
        if len(ring) < 3:  # a segment or a point: no area to refine
            return FeasibleRegion(np.zeros((0, 2)), lp.lps, True)
        pending = None
        for i in range(len(ring)):
            a, b = ring[i], ring[(i + 1) % len(ring)]
            key = tuple(np.round(np.r_[a, b], 9))
            if key not in confirmed:
                pending = (a, b, key)
                break
        if pending is None:
            return FeasibleRegion(ring, lp.lps, True)
        a, b, key = pending
        edge = b - a
        normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)  # outward
        p = lp.support(normal)
        if p is None or float((p - a) @ normal) <= tolerance:
            confirmed.add(key)
        else:
            found.append(p)
    return FeasibleRegion(_hull(np.array(found)), lp.lps, False)


def _hull(points: FloatArray) -> FloatArray:
    """Counter-clockwise hull of 2-D points (gift wrapping is enough for tens)."""
    pts = np.unique(np.round(points, 12), axis=0)
    if len(pts) < 3:
        return np.zeros((0, 2))
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[FloatArray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-15:
            lower.pop()
        lower.append(p)
    upper: list[FloatArray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-15:
            upper.pop()
        upper.append(p)
    ring = np.array(lower[:-1] + upper[:-1])
    return ring if len(ring) >= 3 else np.zeros((0, 2))
