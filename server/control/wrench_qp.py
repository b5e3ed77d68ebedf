"""The wrench-distribution QP of the balancing controller (paper eq. 4–6), with piqp.

Find the balancing wrenches F_bal — one (force, moment) per balancing contact, ON the
robot, at the contact point, in world axes — closest to a default distribution:

    min_F  ½ (F − F_def)ᵀ Q (F − F_def)                                (4)
    s.t.   Σ_k Ad_kᵀ F_k = w_des                    (at the CoM)        (5)
           A_k F_k ≤ b_k                            (contact model)     (6)

where ``Ad_kᵀ F_k = (f_k, m_k + (p_k − x_c) × f_k)`` moves a contact wrench to the
CoM and ``w_des = F_c − m g0 − Ad_intᵀ F_int`` is what the contacts must provide (the
caller forms it).

The default distribution F_def is the Q-weighted minimum-norm solution of (5),
F_def = Q⁻¹Gᵀ(GQ⁻¹Gᵀ)⁻¹ w_des (G the grasp matrix). Its linear cost term
−Q F_def = −Gᵀλ lies in the range of Gᵀ, so on the feasible set of (5) it only adds
the constant −λᵀw_des: minimizing (4) is the same as minimizing ½ FᵀQF. The solver
therefore gets c = 0 for F and no 6 × 6 solve per tick.

**Infeasible ticks.** For an infeasible QP no solver tried returned usable forces
(docs/design-notes.md, "Solver behaviour"), so when piqp reports the hard problem
infeasible (or fails), the tick solves the relaxed problem: (5) becomes
``Σ Ad_kᵀ F_k + s⁺ − s⁻ = w_des`` with s⁺, s⁻ ≥ 0 and the cost gains
ρᵀ(s⁺ + s⁻) — an exact L1 penalty: with ρ large it reproduces the hard solution
whenever that exists, and otherwise keeps the contact wrenches valid while meeting
(5) as well as possible. The result says which one ran
(``ok`` / ``relaxed``) and the slack norm. If even that fails, F_def is returned
(``failed``).

**Solved in the null space of (5).** Moving the moment point from the CoM x_c to
the world origin is an invertible map T(x_c) on wrenches, so (5) is the same as
``G₀ F = T(x_c)⁻¹ w_des =: w₀`` with the grasp matrix G₀ at the origin — constant
while the contacts stand still. Every solution of (5) is then
``F = K w₀ + N z`` with K = Q⁻¹G₀ᵀ(G₀Q⁻¹G₀ᵀ)⁻¹ (the Q-weighted minimum-norm
solution, F_def) and N (6ψ, 6ψ−6) a basis of ker G₀, and since K w₀ is Q-orthogonal
to ker G₀, (4)–(6) become

    min_z  ½ zᵀ (NᵀQN) z     s.t.   (C N) z ≤ h − (C K) w₀

with C, h the stacked contact rows of (6): the same optimum, 6 fewer variables, no
equality, and per tick only the right-hand side h − (C K) w₀ changes. (While
contacts switch, Q and h change with the contact shares and the constant matrices
are recomputed.)

A point contact (its moment rows admit only τ = 0) adds τ_k = 0 to the equalities
and drops those rows: fewer variables, and no bundle of always-tight rows.

**Active-set shortcut** (server/control/qp_active_set.py). Each tick first tries the
last piqp solution's active set; its candidate is the exact optimum iff every row
holds and every multiplier is ≥ 0, both checked. Standing on two feet F = F_def and piqp
does not run (``iterations`` = 0 marks such a tick).

The solvers live as long as the contact set: :meth:`set_contacts` calls ``setup``,
:meth:`solve` calls ``update`` with the new right-hand side, then ``solve``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt
import piqp
from scipy.spatial import ConvexHull, QhullError

from server.control.qp_active_set import ActiveSetShortcut
from server.core.types import FloatArray

IntArray = npt.NDArray[np.intp]
QPStatus = Literal["ok", "relaxed", "failed", "no_contacts"]

_SOLVED = piqp.PIQP_SOLVED
SLACK_TOLERANCE = 1e-3
"""Slack norm [N, N·m] above which eq. (5) is reported as relaxed."""
ACTIVE_TOLERANCE = 1e-6
"""A contact row whose slack in piqp's solution is below this is active [N]."""


@dataclass(frozen=True)
class ContactConstraint:
    """One balancing contact as the QP sees it."""

    name: str
    position: FloatArray
    """(3,) contact point p_k in the world [m]."""
    a_world: FloatArray
    """(r, 6) rows of the contact model on (force, moment at p_k) in world axes."""
    b: FloatArray
    """(r,) right-hand side [N, N·m]."""


class QPResult(NamedTuple):
    """One tick's balancing wrenches (a NamedTuple: built every tick, a tenth of
    a frozen dataclass's construction time)."""

    forces: FloatArray
    """(ψ, 6) balancing wrenches on the robot at the contact points, world axes."""
    status: QPStatus
    slack_norm: float
    """‖s⁺ − s⁻‖ [N, N·m]: how much of eq. (5) could not be met."""
    solve_us: float
    """Wall time of update + solve [µs]."""
    iterations: int


@dataclass(frozen=True)
class QPWeights:
    """Q of eq. (4) per contact (diagonal) and the slack weight ρ."""

    force: float = 1.0
    """Weight on force deviations [1/N²]."""
    moment: float = 10.0
    """Weight on moment deviations [1/(N·m)²]: prefer redistributing forces."""
    slack_force_xy: float = 1e5
    """ρ on the horizontal force rows of eq. (5): the cheapest to give up (the CoM
    then accelerates less than asked)."""
    slack: float = 1e5
    """ρ on the vertical force and the moment rows: giving those up tips the robot."""


class WrenchDistributionQP:
    """Eq. (4)–(6) for a fixed set of balancing contacts, persistent solvers.

    Two piqp solvers live as long as the contact set: the hard problem (4)–(6) in
    the null space of (5), solved every tick, and the relaxed one (L1 slack on
    eq. 5), solved only on the ticks where piqp reports the hard one infeasible or
    fails. A feasible tick costs one small QP (6ψ − 6 variables, no equality); an
    infeasible one costs both.
    """

    def __init__(self, weights: QPWeights = QPWeights()) -> None:
        self.weights = weights
        self.contacts: tuple[ContactConstraint, ...] = ()
        self._hard: piqp.DenseSolver | None = None
        self._relaxed: piqp.DenseSolver | None = None

    @property
    def num_contacts(self) -> int:
        return len(self.contacts)

    def set_contacts(self, contacts: Sequence[ContactConstraint]) -> None:
        """New contact set: rebuild the problems and ``setup`` fresh solvers."""
        self.contacts = tuple(contacts)
        psi = len(self.contacts)
        if psi == 0:
            self._hard = self._relaxed = None
            return
        w = self.weights
        nf = 6 * psi
        q_diag = np.tile([w.force] * 3 + [w.moment] * 3, psi)
        self._q_diag = q_diag
        rows = sum(c.a_world.shape[0] for c in self.contacts)
        g_f = np.zeros((rows, nf))
        h_u = np.zeros(rows)
        r = 0
        for k, contact in enumerate(self.contacts):
            nr = contact.a_world.shape[0]
            g_f[r : r + nr, 6 * k : 6 * k + 6] = contact.a_world
            h_u[r : r + nr] = contact.b
            r += nr
        h_l = np.full(rows, -np.inf)
        self._h_u_base = h_u.copy()
        self._h_u = h_u
        self._row_ranges = []
        r = 0
        for contact in self.contacts:
            self._row_ranges.append((r, r + contact.a_world.shape[0]))
            r += contact.a_world.shape[0]
        self._shares = np.ones(psi)
        self._row_contact = np.repeat(
            np.arange(psi), [c.a_world.shape[0] for c in self.contacts]
        )
        """(rows,) the contact of each contact-model row."""
        self._solvers_stale = False
        """set_shares changed P (and h_u) since the solvers last got them."""
        self._positions = np.array([c.position for c in self.contacts])
        self._grasp = np.zeros((6, nf))
        for k in range(psi):
            self._grasp[:, 6 * k : 6 * k + 6] = np.eye(6)
        self._force_selector = np.zeros((3, nf))
        for k, position in enumerate(self._positions):
            self._force_selector[:, 6 * k : 6 * k + 3] = np.eye(3)
            px, py, pz = position
            self._grasp[3:, 6 * k : 6 * k + 3] = [
                [0, -pz, py],
                [pz, 0, -px],
                [-py, px, 0],
            ]
        self._moment_rows_at_origin = self._grasp[3:].copy()
        self._moment_shift = np.zeros((3, nf))
        self._skew_com = np.zeros((3, 3))
        self._b = np.zeros(6)

        # G(x_c) is affine in the CoM: vec(G(x_c)) = vec(G(0)) + S_c x_c, with vec in
        # column-major order (the solver's), so a tick writes A with two numpy calls.
        self._a_at_zero = self._column_major(self.grasp_matrix(np.zeros(3)))
        self._a_slope = np.column_stack(
            [
                self._column_major(self.grasp_matrix(e)) - self._a_at_zero
                for e in np.eye(3)
            ]
        )
        self._a_shift = np.zeros(self._a_at_zero.shape)
        self.grasp_matrix(np.zeros(3))
        self._a_current = np.zeros((6, nf), order="F")  # G(x_c), the relaxed A
        self._a_current_flat = self._a_current.T.reshape(-1)  # a view, column-major
        assert np.shares_memory(self._a_current_flat, self._a_current)
        # hard problem in the null space of (5): x = z, F = K w₀ + N z. A contact
        # whose moment rows admit only τ = 0 (a point contact) adds τ_k = 0 to the
        # equalities; its moment-only rows are then implied and dropped: no
        # degenerate bundle of tight rows.
        grasp_at_origin = self._moment_rows_at_origin  # (3, nf) moment rows of G₀
        equalities = [self._force_selector, grasp_at_origin]
        kept = np.ones(rows, dtype=bool)
        for k, (r0, r1) in enumerate(self._row_ranges):
            a, b = self.contacts[k].a_world, self.contacts[k].b
            moment_only = (np.abs(a[:, :3]).max(axis=1) == 0.0) & (b == 0.0)
            if _only_zero_moment(a[moment_only, 3:]):
                zero_moment = np.zeros((3, nf))
                zero_moment[:, 6 * k + 3 : 6 * k + 6] = np.eye(3)
                equalities.append(zero_moment)
                kept[r0:r1] &= ~moment_only
        a_eq = np.vstack(equalities)
        _, sv, vt = np.linalg.svd(a_eq)
        assert sv[-1] > 1e-9, "the equalities are independent"
        n_eq = a_eq.shape[0]
        self._null = np.ascontiguousarray(vt[n_eq:].T)  # N (nf, nf − n_eq)
        self._a_eq = a_eq
        self._kept = np.flatnonzero(kept)
        self._c_rows = np.ascontiguousarray(g_f[self._kept])
        self._h_kept = h_u[self._kept]
        self._c_null = np.asfortranarray(self._c_rows @ self._null)  # C N
        self._w0_and_one = np.zeros(7)
        """(w₀, 1): the tick map's argument."""
        self._w0_and_one[6] = 1.0
        self._w0 = self._w0_and_one[:6]
        self._h_z = np.zeros(len(self._kept))
        self._h_shift = np.zeros(len(self._kept))
        self._forces = np.zeros(nf)
        self._shortcut = ActiveSetShortcut()
        nz = nf - n_eq
        self._reduce(q_diag)
        self._hard = _solver(
            self._p_null,
            np.zeros(nz),
            None,
            None,
            self._c_null,
            np.full(len(self._kept), -np.inf),
            self._h_kept,
            None,
        )
        # relaxed problem: x = (F, s⁺, s⁻), G F + s⁺ − s⁻ = w_des, s ≥ 0
        n = nf + 12
        p = np.zeros((n, n))
        p[:nf, :nf] = np.diag(q_diag)
        c = np.zeros(n)
        slack_weights = np.array([w.slack_force_xy] * 2 + [w.slack] * 4)
        c[nf:] = np.tile(slack_weights, 2)
        self._a_relaxed = np.zeros((6, n), order="F")
        self._a_relaxed[:, :nf] = self._grasp
        self._a_relaxed[:, nf : nf + 6] = np.eye(6)
        self._a_relaxed[:, nf + 6 :] = -np.eye(6)
        g = np.zeros((rows, n))
        g[:, :nf] = g_f
        x_l = np.full(n, -np.inf)
        x_l[nf:] = 0.0
        self._relaxed = _solver(p, c, self._a_relaxed, self._b, g, h_l, h_u, x_l)
        self._p_relaxed = np.asfortranarray(p)

    def set_shares(
        self, shares: FloatArray, keep_min: FloatArray | None = None
    ) -> None:
        """Scale contact k's wrench set by shares[k] ∈ (0, 1], its weight by 1/share².

        Used while switching contacts (server/control/contact_switching.py): a
        contact with a small share can carry little and costs much, so load moves off
        it smoothly.
        """
        shares = np.asarray(shares, dtype=float)
        if np.array_equal(shares, self._shares) or self._hard is None:
            return
        # keep_min[k]: contact k is joining: it keeps its wrench set (and so its
        # minimum normal force: a hand keeps pressing) and only its weight changes
        self._shares = shares.copy()
        # a joining contact keeps its set; only its weight grows
        scale = shares if keep_min is None else np.where(keep_min, 1.0, shares)
        np.multiply(self._h_u_base, scale[self._row_contact], out=self._h_u)
        self._h_kept[:] = self._h_u[self._kept]
        diag = self._q_diag / np.repeat(shares, 6) ** 2
        nf = 6 * self.num_contacts
        self._p_relaxed[np.arange(nf), np.arange(nf)] = diag
        self._reduce(diag)  # new Q: the shortcut refactors its guess
        # the solvers get the new P (and h_u) only before they next solve: while
        # contacts switch the shares change every tick, piqp runs on few of them
        self._solvers_stale = True

    def _reduce(self, q_diag: FloatArray) -> None:
        """The null-space problem's matrices for the weights Q = diag(q_diag)."""
        a_eq, null = self._a_eq, self._null
        q_inv_at = a_eq.T / q_diag[:, None]
        # the Q-weighted minimum-norm solution of (5) and τ_k = 0: only the w₀
        # columns matter (the zero moments have a zero right-hand side)
        self._k_min_norm = np.ascontiguousarray(
            (q_inv_at @ np.linalg.inv(a_eq @ q_inv_at))[:, :6]
        )  # K (nf, 6)
        self._c_k = np.ascontiguousarray(self._c_rows @ self._k_min_norm)  # C K
        self._p_null = np.asfortranarray(null.T @ (q_diag[:, None] * null))
        self._shortcut.set_problem(
            self._p_null, self._c_null, self._c_k, self._h_kept, self._k_min_norm, null
        )

    def grasp_matrix(self, com: FloatArray) -> FloatArray:
        """[Ad_1ᵀ … Ad_ψᵀ] (6, 6ψ): contact wrenches -> total wrench at the CoM.

        The moment rows are [p_k − x_c]× = [p_k]× − [x_c]× on each force block, so
        G(x_c) = G(0) − [x_c]× S with S (3, 6ψ) selecting the force components.
        """
        x, y, z = com
        skew = self._skew_com
        skew[0, 1], skew[0, 2], skew[1, 0] = -z, y, z
        skew[1, 2], skew[2, 0], skew[2, 1] = -x, -y, x
        np.dot(skew, self._force_selector, out=self._moment_shift)
        np.subtract(
            self._moment_rows_at_origin, self._moment_shift, out=self._grasp[3:]
        )
        return self._grasp

    @staticmethod
    def _column_major(matrix: FloatArray) -> FloatArray:
        return np.asfortranarray(matrix).T.reshape(-1).copy()

    def default_distribution(
        self, grasp: FloatArray, wrench_at_com: FloatArray
    ) -> FloatArray:
        """F_def (6ψ,): the Q-weighted minimum-norm solution of eq. (5)."""
        q_inv_gt = grasp.T / self._q_diag[:, None]
        return q_inv_gt @ np.linalg.solve(grasp @ q_inv_gt, wrench_at_com)

    def solve(self, com: FloatArray, wrench_at_com: FloatArray) -> QPResult:
        """Balancing wrenches for CoM x_c (3,) [m], w_des (6,) [N, N·m] at the CoM."""
        psi = self.num_contacts
        if self._hard is None or self._relaxed is None:
            return QPResult(
                np.zeros((0, 6)),
                "no_contacts",
                float(np.linalg.norm(wrench_at_com)),
                0.0,
                0,
            )
        nf = 6 * psi
        start = time.perf_counter()
        # w₀ = T(x_c)⁻¹ w_des: the same wrench with its moment at the world origin,
        # move_moment_point written out in floats (0.3 µs; the call costs 2 µs)
        cx, cy, cz = com.tolist()
        fx, fy, fz, mx, my, mz = wrench_at_com.tolist()
        w0 = self._w0
        w0[:] = (
            fx,
            fy,
            fz,
            mx + cy * fz - cz * fy,
            my + cz * fx - cx * fz,
            mz + cx * fy - cy * fx,
        )
        known = self._shortcut.solution(self._w0_and_one)
        if known is not None:  # the last tick's active set is still optimal
            elapsed = (time.perf_counter() - start) * 1e6
            return QPResult(known.copy(), "ok", 0.0, elapsed, 0)
        h_z = self._h_z
        np.dot(self._c_k, w0, out=self._h_shift)
        np.subtract(self._h_kept, self._h_shift, out=h_z)  # h − C K w₀
        hard = self._hard
        relaxed = self._relaxed
        if self._solvers_stale:  # new shares since the last solve
            hard.update(P=self._p_null)
            relaxed.update(P=self._p_relaxed, h_u=self._h_u)
            self._solvers_stale = False
        hard.update(h_u=h_z)
        status = hard.solve()
        result = hard.result
        z = result.x
        iterations = int(result.info.iter)
        if status == _SOLVED and math.isfinite(float(z.sum())):
            slack = h_z - self._c_null @ z
            self._shortcut.take(np.flatnonzero(slack < ACTIVE_TOLERANCE))
            forces = self._forces
            np.dot(self._k_min_norm, w0, out=forces)
            forces += self._null @ z  # F = K w₀ + N z
            elapsed = (time.perf_counter() - start) * 1e6
            return QPResult(
                forces.reshape(psi, 6).copy(), "ok", 0.0, elapsed, iterations
            )
        np.dot(self._a_slope, com, out=self._a_shift)
        np.add(self._a_at_zero, self._a_shift, out=self._a_current_flat)  # G(x_c)
        grasp = self._a_current
        self._b[:] = wrench_at_com
        self._a_relaxed[:, :nf] = grasp
        relaxed.update(A=self._a_relaxed, b=self._b)
        status = relaxed.solve()
        result = relaxed.result
        x = result.x
        iterations += int(result.info.iter)
        elapsed = (time.perf_counter() - start) * 1e6
        if status != _SOLVED or not math.isfinite(float(x.sum())):
            # Last resort: the default distribution itself, which at least meets (5).
            f_def = self.default_distribution(grasp, wrench_at_com)
            return QPResult(
                f_def.reshape(psi, 6).copy(), "failed", math.nan, elapsed, iterations
            )
        slack = x[nf : nf + 6] - x[nf + 6 :]
        slack_norm = math.sqrt(float(slack @ slack))
        status_text: QPStatus = "ok" if slack_norm <= SLACK_TOLERANCE else "relaxed"
        return QPResult(
            x[:nf].reshape(psi, 6).copy(), status_text, slack_norm, elapsed, iterations
        )


def _only_zero_moment(rows: FloatArray) -> bool:
    """Do homogeneous rows (k, 3) on a moment admit only τ = 0 ({τ: Aτ ≤ 0} = {0})?

    True iff the rows positively span R³: the origin strictly inside their hull.
    """
    if len(rows) < 4:
        return False
    try:
        hull = ConvexHull(rows)
    except QhullError:  # flat or degenerate: they do not span
        return False
    return bool(np.all(hull.equations[:, -1] < -1e-9))


def _solver(
    p: FloatArray,
    c: FloatArray,
    a: FloatArray | None,
    b: FloatArray | None,
    g: FloatArray,
    h_l: FloatArray,
    h_u: FloatArray,
    x_l: FloatArray | None,
) -> piqp.DenseSolver:
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.preconditioner_reuse_on_update = True
    solver.settings.max_iter = 60
    # The duality-gap test adds ~3 interior-point iterations for a 1e-5 N gain.
    solver.settings.check_duality_gap = False
    solver.setup(
        np.asfortranarray(p),
        c,
        None if a is None else np.asfortranarray(a),
        b,
        np.asfortranarray(g),
        h_l,
        h_u,
        x_l,
        None,
    )
    return solver
