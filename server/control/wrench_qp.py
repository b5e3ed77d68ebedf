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
import piqp

from server.control.qp_active_set import ActiveSetShortcut
from server.control.wrench_qp_matrices import (
    ContactRows,
    GraspMaps,
    NullSpaceProblem,
    RelaxedProblem,
    grasp_maps,
    null_space_problem,
    piqp_solver,
    relaxed_problem,
    stack_contact_rows,
)
from server.core.types import FloatArray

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
    infeasible one costs both. The matrices of a contact set are built by
    server/control/wrench_qp_matrices.py.
    """

    def __init__(self, weights: QPWeights = QPWeights()) -> None:
        self.weights = weights
        self.contacts: tuple[ContactConstraint, ...] = ()
        self._hard: piqp.DenseSolver | None = None
        self._relaxed: piqp.DenseSolver | None = None
        self._q_diag = np.zeros(0)
        """Diagonal of Q (eq. 4) at full shares (6ψ,)."""
        self._shares = np.ones(0)
        """Share of its wrench set per contact (set_shares)."""
        self._solvers_stale = False
        """set_shares changed P (and h) since the solvers last got them."""
        self._rows: ContactRows | None = None
        self._maps: GraspMaps | None = None
        self._null_space: NullSpaceProblem | None = None
        self._relaxed_problem: RelaxedProblem | None = None
        self._shortcut = ActiveSetShortcut()

    @property
    def num_contacts(self) -> int:
        return len(self.contacts)

    @property
    def weights_diagonal(self) -> FloatArray:
        """(6ψ,) diagonal of Q in eq. (4) at full shares (a read-only view)."""
        view = self._q_diag.view()
        view.flags.writeable = False
        return view

    def set_contacts(self, contacts: Sequence[ContactConstraint]) -> None:
        """New contact set: rebuild the problems and ``setup`` fresh solvers."""
        self.contacts = tuple(contacts)
        psi = len(self.contacts)
        if psi == 0:
            self._hard = self._relaxed = None
            return
        w = self.weights
        q_diag = np.tile([w.force] * 3 + [w.moment] * 3, psi)
        self._q_diag = q_diag
        self._shares = np.ones(psi)
        self._solvers_stale = False
        rows = self._rows = stack_contact_rows(self.contacts)
        maps = self._maps = grasp_maps(np.array([c.position for c in self.contacts]))
        null_space = self._null_space = null_space_problem(self.contacts, rows, maps)
        self._shortcut = ActiveSetShortcut()
        self._reduce(q_diag)
        self._hard = piqp_solver(
            null_space.p_null,  # type: ignore[arg-type]
            np.zeros(null_space.null.shape[1]),
            None,
            None,
            null_space.c_null,
            np.full(len(null_space.kept), -np.inf),
            null_space.kept_bound,
            None,
        )
        slack_weights = np.array([w.slack_force_xy] * 2 + [w.slack] * 4)
        self._relaxed_problem, self._relaxed = relaxed_problem(
            q_diag, slack_weights, rows, maps
        )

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
        rows, null_space = self._rows, self._null_space
        relaxed = self._relaxed_problem
        assert rows is not None and null_space is not None and relaxed is not None
        # keep_min[k]: contact k is joining: it keeps its wrench set (and so its
        # minimum normal force: a hand keeps pressing) and only its weight changes
        self._shares = shares.copy()
        scale = shares if keep_min is None else np.where(keep_min, 1.0, shares)
        np.multiply(rows.base_bound, scale[rows.contact], out=rows.bound)
        null_space.kept_bound[:] = rows.bound[null_space.kept]
        diag = self._q_diag / np.repeat(shares, 6) ** 2
        nf = 6 * self.num_contacts
        relaxed.p[np.arange(nf), np.arange(nf)] = diag
        self._reduce(diag)  # new Q: the shortcut refactors its guess
        # the solvers get the new P (and h_u) only before they next solve: while
        # contacts switch the shares change every tick, piqp runs on few of them
        self._solvers_stale = True

    def _reduce(self, q_diag: FloatArray) -> None:
        """The null-space problem's matrices for the weights Q = diag(q_diag)."""
        ns = self._null_space
        assert ns is not None
        ns.reduce(q_diag)
        self._shortcut.set_problem(
            ns.p_null, ns.c_null, ns.c_k, ns.kept_bound, ns.k_min_norm, ns.null
        )

    def grasp_matrix(self, com: FloatArray) -> FloatArray:
        """[Ad_1ᵀ … Ad_ψᵀ] (6, 6ψ): contact wrenches -> total wrench at the CoM.

        The moment rows are [p_k − x_c]× = [p_k]× − [x_c]× on each force block, so
        G(x_c) = G(0) − [x_c]× S with S (3, 6ψ) selecting the force components.
        A workspace, overwritten by the next call.
        """
        assert self._maps is not None, "set_contacts first"
        return self._maps.at(com)

    def default_distribution(
        self, grasp: FloatArray, wrench_at_com: FloatArray
    ) -> FloatArray:
        """F_def (6ψ,): the Q-weighted minimum-norm solution of eq. (5)."""
        q_inv_gt = grasp.T / self._q_diag[:, None]
        return q_inv_gt @ np.linalg.solve(grasp @ q_inv_gt, wrench_at_com)

    def solve(self, com: FloatArray, wrench_at_com: FloatArray) -> QPResult:
        """Balancing wrenches for CoM x_c (3,) [m], w_des (6,) [N, N·m] at the CoM.

        The last active set first (no solver), then the hard problem, then the
        relaxed one (module docstring).
        """
        if self._hard is None or self._relaxed is None:
            return QPResult(
                np.zeros((0, 6)),
                "no_contacts",
                float(np.linalg.norm(wrench_at_com)),
                0.0,
                0,
            )
        start = time.perf_counter()
        null_space = self._null_space
        assert null_space is not None
        # w₀ = T(x_c)⁻¹ w_des: the same wrench with its moment at the world origin,
        # move_moment_point written out in floats (0.3 µs; the call costs 2 µs)
        cx, cy, cz = com.tolist()
        fx, fy, fz, mx, my, mz = wrench_at_com.tolist()
        null_space.w0[:] = (
            fx,
            fy,
            fz,
            mx + cy * fz - cz * fy,
            my + cz * fx - cx * fz,
            mz + cx * fy - cy * fx,
        )
        known = self._shortcut.solution(null_space.w0_and_one)
        if known is not None:  # the last tick's active set is still optimal
            elapsed = (time.perf_counter() - start) * 1e6
            return QPResult(known.copy(), "ok", 0.0, elapsed, 0)
        result, iterations = self._solve_hard(null_space, start)
        if result is not None:
            return result
        return self._solve_relaxed(com, wrench_at_com, start, iterations)

    def _solve_hard(
        self, null_space: NullSpaceProblem, start: float
    ) -> tuple[QPResult | None, int]:
        """piqp on the null-space problem: the result (None if piqp found it
        infeasible or failed) and piqp's iterations."""
        hard, relaxed = self._hard, self._relaxed
        assert hard is not None and relaxed is not None
        h_z = null_space.h_z
        np.dot(null_space.c_k, null_space.w0, out=null_space.h_shift)
        np.subtract(null_space.kept_bound, null_space.h_shift, out=h_z)  # h − C K w₀
        if self._solvers_stale:  # new shares since the last solve
            assert self._rows is not None and self._relaxed_problem is not None
            hard.update(P=null_space.p_null)
            relaxed.update(P=self._relaxed_problem.p, h_u=self._rows.bound)
            self._solvers_stale = False
        hard.update(h_u=h_z)
        status = hard.solve()
        result = hard.result
        z = result.x
        iterations = int(result.info.iter)
        if status != _SOLVED or not math.isfinite(float(z.sum())):
            return None, iterations
        slack = h_z - null_space.c_null @ z
        self._shortcut.take(np.flatnonzero(slack < ACTIVE_TOLERANCE))
        forces = null_space.forces
        np.dot(null_space.k_min_norm, null_space.w0, out=forces)
        forces += null_space.null @ z  # F = K w₀ + N z
        elapsed = (time.perf_counter() - start) * 1e6
        psi = self.num_contacts
        return (
            QPResult(forces.reshape(psi, 6).copy(), "ok", 0.0, elapsed, iterations),
            iterations,
        )

    def _solve_relaxed(
        self,
        com: FloatArray,
        wrench_at_com: FloatArray,
        start: float,
        iterations: int,
    ) -> QPResult:
        """piqp on the relaxed problem; F_def if even that fails."""
        maps, problem, relaxed = self._maps, self._relaxed_problem, self._relaxed
        assert maps is not None and problem is not None and relaxed is not None
        psi = self.num_contacts
        nf = 6 * psi
        np.dot(maps.slope, com, out=maps.shift)
        np.add(maps.at_zero, maps.shift, out=maps.current_flat)  # G(x_c)
        grasp = maps.current
        problem.b[:] = wrench_at_com
        problem.a[:, :nf] = grasp
        relaxed.update(A=problem.a, b=problem.b)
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
