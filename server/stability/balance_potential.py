"""The balance potential H on the GIWC (paper eq. 9–16) and the interaction wrenches.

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
each would add a full 1/d_i to H — a softer form of the bias that duplicate faces
give H, pulling its minimizer towards their side (docs/design-notes.md, "The
duplicate-face bias of H"). So H weighs each face by
``w_i = 1 / Σ_j exp(−(‖a_i − a_j‖/θ)²)`` with θ = :data:`PARALLEL_FACE_SCALE`
(1 mrad): ``H = Σ w_i/d_i``. A cluster of n nearly
equal faces counts about once, an isolated face has w_i = 1 to machine precision
(faces of a generic stance are ≫ θ apart), the weights vary smoothly with the
stance (no threshold), and H stays convex. Every face decides feasibility and margin.

Public API: :class:`BalancePotential` (``evaluate``, ``hessian``, ``margin``,
``face_distances``, ``balancing_wrench``, ``update_interaction``,
``update_interaction_wrench_at_origin``, ``argmin``, ``weight``) on a
:class:`server.stability.giwc.Giwc`; :class:`InteractionWrench`,
:func:`interaction_wrench_at_origin`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from server.core.constants import STANDARD_GRAVITY
from server.core.errors import GeometryError
from server.core.types import FloatArray
from server.polyhedra.wrench_polyhedra import chebyshev_center
from server.stability.giwc import Giwc
from server.stability.wrenches import wrench_of_force_at_point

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
    """(6,) total wrench at the world origin of interaction wrenches on the robot."""
    total = np.zeros(6)
    for w in wrenches:
        if isinstance(w, InteractionWrench):
            p, f, t = w.point, w.force, w.torque
        else:
            p, f, t = w
        total += wrench_of_force_at_point(_triple(p), _triple(f), _triple(t))
    return total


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
    :meth:`update_interaction` every tick (~5 µs per wrench; the controller passes
    the total, :meth:`update_interaction_wrench_at_origin`, under 1 µs).
    """

    def __init__(
        self,
        giwc: Giwc,
        mass: float,
        interaction_wrenches: Iterable[InteractionLike] = (),
        gravity: float = STANDARD_GRAVITY,
    ) -> None:
        """Args:
        giwc: from :func:`compute_giwc`.
        mass: robot mass m [kg], > 0.
        interaction_wrenches: on the robot, as :class:`InteractionWrench` or
            ``(point, force, torque)`` triples.
        gravity: g [m/s²], > 0: gravity is (0, 0, −g) (the controller passes its
            robot model's).
        """
        if not (math.isfinite(mass) and mass > 0.0):
            raise GeometryError(f"mass must be finite and > 0 kg, got {mass}")
        if not (math.isfinite(gravity) and gravity > 0.0):
            raise GeometryError(f"gravity must be finite and > 0 m/s², got {gravity}")
        self.giwc = giwc
        self.mass = float(mass)
        self.gravity = float(gravity)
        """g [m/s²]: gravity is (0, 0, −g) in the world."""
        self.weight = self.mass * self.gravity
        """m g [N]."""
        weight = self.weight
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
        self._d0_stale = False
        m = len(self._d0)
        # per tick, d (eq. 11) in one product: d = [A N | G | d0_base] (w_int, c, 1)
        self._affine = np.ascontiguousarray(np.c_[self._an, self._G, self._d0_base])
        self._x = np.zeros(9)
        """(w_int (6), x_c, y_c, 1): w_int the interaction wrench at the origin
        (no separate view of it: the object must survive pickling)."""
        self._x[8] = 1.0
        self._d = np.zeros(m)
        # rows (1/d, 1/d²) times columns (w, −G w): H (eq. 13) and ∇H (eq. 14)
        self._powers = np.zeros((2, m))
        self._weights_and_slopes = np.ascontiguousarray(np.c_[self._w, -self._Gw])
        self._sums = np.zeros((2, 3))
        self.update_interaction(interaction_wrenches)

    # -- interaction updates (per tick) --

    @property
    def interaction_wrench_at_origin(self) -> FloatArray:
        """(6,) current total interaction wrench at the world origin [N, N·m]."""
        return self._x[:6].copy()

    @property
    def offsets(self) -> FloatArray:
        """(m,) d0: face distances at (x_c, y_c) = (0, 0) [N]."""
        return self._offsets().copy()

    def _offsets(self) -> FloatArray:
        """d0 = d0_base + (A N) w_int (m,) [N], formed when first needed after an
        interaction update (the tick's :meth:`evaluate` does without it)."""
        if self._d0_stale:
            np.dot(self._an, self._x[:6], out=self._d0)
            self._d0 += self._d0_base
            self._d0_stale = False
        return self._d0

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
        # d0 = b − A ŵ_bal(0) = d0_base + (A N) w_int, formed by _offsets on demand
        self._x[:6] = wrench
        self._d0_stale = True

    # -- evaluation (per tick) --

    def face_distances(self, com_xy: npt.ArrayLike) -> FloatArray:
        """(m,) d_i (eq. 11) [N] at the CoM position (x_c, y_c) [m]."""
        return self._offsets() + self._G @ np.asarray(com_xy, dtype=float)

    def margin(self, com_xy: npt.ArrayLike) -> float:
        """min_i d_i [N]: > 0 inside the GIWC, ≤ 0 outside."""
        return float(self.face_distances(com_xy).min())

    def evaluate(self, com_xy: npt.ArrayLike) -> PotentialEvaluation:
        """H (eq. 13), ∇H (eq. 14) and feasibility at (x_c, y_c) [m]."""
        # per-tick call: written into preallocated buffers (an object evaluates in
        # one thread at a time: the controller's, a view's or a request's own)
        x, d = self._x, self._d
        x[6] = com_xy[0]  # type: ignore[index]
        x[7] = com_xy[1]  # type: ignore[index]
        np.dot(self._affine, x, out=d)  # d = d0 + G c (eq. 11)
        if d[d.argmin()] <= 0.0:  # argmin: a third of the cost of min()
            grad = -self._G[d <= 0.0].sum(axis=0)
            return PotentialEvaluation(math.inf, grad, False)
        powers = self._powers
        np.divide(1.0, d, out=powers[0])
        np.multiply(powers[0], powers[0], out=powers[1])
        sums = self._sums
        np.dot(powers, self._weights_and_slopes, out=sums)
        # eq. (13)-(14) with face weights: ∂(w_i/d_i)/∂c = −w_i G_i / d_i²
        return PotentialEvaluation(float(sums[0, 0]), sums[1, 1:].copy(), True)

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
        weight = self.weight
        grav = np.array([0.0, 0.0, weight, weight * y, -weight * x, 0.0])
        return grav - self._x[:6]

    # -- eq. (16) --

    def _argmin_start(self, initial_com_xy: npt.ArrayLike | None) -> FloatArray | None:
        """``initial_com_xy`` if strictly feasible, else the Chebyshev centre of the
        feasible CoM region; None when that region is empty (or too thin)."""
        if initial_com_xy is not None:
            c0 = np.asarray(initial_com_xy, dtype=float)
            if c0.shape == (2,) and np.all(np.isfinite(c0)) and self.margin(c0) > 0:
                return c0
        length = self.giwc.characteristic_length
        start, radius = chebyshev_center(
            -self._G, self._offsets(), radius_cap=1e3 * length
        )
        if not radius > 1e-12 * length or self.margin(start) <= 0.0:
            return None
        return start

    def _damped_step(
        self, c: FloatArray, step: FloatArray, val: float, decrement: float
    ) -> FloatArray | None:
        """c + α step: α ≤ 1 keeps every d_i > 0 (99 % of the way to the nearest
        face), halved until H decreases enough (Armijo); None when α underflows."""
        slope = self._G @ step
        d = self.face_distances(c)
        shrinking = slope < 0.0
        alpha = 1.0
        if np.any(shrinking):
            alpha = min(1.0, 0.99 * float(np.min(-d[shrinking] / slope[shrinking])))
        while alpha > 1e-16:
            trial = c + alpha * step
            if self.evaluate(trial).value <= val - 0.25 * alpha * decrement:
                return trial
            alpha *= 0.5
        return None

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
        start = self._argmin_start(initial_com_xy)
        if start is None:
            return ArgminResult(False, False, None, math.inf, -math.inf, None, 0)
        length = self.giwc.characteristic_length
        ref_xy = self.giwc.reference_point[:2]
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
            trial = self._damped_step(c, step, val, decrement)
            if trial is None:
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
