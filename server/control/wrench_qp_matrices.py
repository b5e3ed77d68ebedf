"""The matrices of the wrench QP (server/control/wrench_qp.py) for one contact set.

Built once per contact set by :meth:`WrenchDistributionQP.set_contacts
<server.control.wrench_qp.WrenchDistributionQP.set_contacts>`, in four groups:

* :class:`ContactRows` — the contact model (6) of every contact, stacked;
* :class:`GraspMaps` — the grasp matrix G(x_c) of eq. (5), affine in the CoM;
* :class:`NullSpaceProblem` — (4)–(6) in the null space of (5), F = K w₀ + N z;
* :class:`RelaxedProblem` — (4)–(6) with the L1 slack on (5).

The per-tick buffers of each group live with it (written in place each tick).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
import piqp
from scipy.spatial import ConvexHull, QhullError

from server.core.types import FloatArray

IntArray = npt.NDArray[np.intp]


class Constraint(Protocol):
    """One balancing contact as the QP sees it (a ``ContactConstraint``)."""

    name: str
    position: FloatArray
    a_world: FloatArray
    b: FloatArray


@dataclass
class ContactRows:
    """Eq. (6) of every contact, stacked: C F ≤ h on F = (F_1, …, F_ψ)."""

    matrix: FloatArray
    """(r, 6ψ) C: each contact's rows on its own wrench block."""
    base_bound: FloatArray
    """(r,) h of the full wrench sets [N, N·m]."""
    bound: FloatArray
    """(r,) h with each contact's set scaled by its share (while switching)."""
    contact: IntArray
    """(r,) the contact of each row."""
    ranges: tuple[tuple[int, int], ...]
    """Row range of each contact."""


def stack_contact_rows(contacts: Sequence[Constraint]) -> ContactRows:
    nf = 6 * len(contacts)
    rows = sum(c.a_world.shape[0] for c in contacts)
    g_f = np.zeros((rows, nf))
    h_u = np.zeros(rows)
    ranges = []
    r = 0
    for k, contact in enumerate(contacts):
        nr = contact.a_world.shape[0]
        g_f[r : r + nr, 6 * k : 6 * k + 6] = contact.a_world
        h_u[r : r + nr] = contact.b
        ranges.append((r, r + nr))
        r += nr
    counts = [c.a_world.shape[0] for c in contacts]
    return ContactRows(
        g_f, h_u.copy(), h_u, np.repeat(np.arange(len(contacts)), counts), tuple(ranges)
    )


@dataclass
class GraspMaps:
    """G(x_c) = [Ad_1ᵀ … Ad_ψᵀ] (6, 6ψ) of eq. (5), and its column-major affine form
    vec G(x_c) = vec G(0) + slope x_c (the relaxed solver's layout)."""

    grasp: FloatArray
    """(6, 6ψ) G(x_c) of the last :meth:`at` (a workspace)."""
    force_selector: FloatArray
    """(3, 6ψ) S: the force components of F."""
    moment_rows_at_origin: FloatArray
    """(3, 6ψ) the moment rows of G(0): [p_k]× on each force block, I on moments."""
    moment_shift: FloatArray
    skew_com: FloatArray
    at_zero: FloatArray
    """(36ψ,) vec G(0), column-major."""
    slope: FloatArray
    """(36ψ, 3) ∂ vec G / ∂x_c."""
    shift: FloatArray
    current: FloatArray
    """(6, 6ψ) G(x_c) in Fortran order, written through :attr:`current_flat`."""
    current_flat: FloatArray

    def at(self, com: FloatArray) -> FloatArray:
        """G(x_c) for the CoM x_c (3,) [m], written into :attr:`grasp`.

        The moment rows are [p_k − x_c]× = [p_k]× − [x_c]× on each force block, so
        G(x_c) = G(0) − [x_c]× S.
        """
        x, y, z = com
        skew = self.skew_com
        skew[0, 1], skew[0, 2], skew[1, 0] = -z, y, z
        skew[1, 2], skew[2, 0], skew[2, 1] = -x, -y, x
        np.dot(skew, self.force_selector, out=self.moment_shift)
        np.subtract(self.moment_rows_at_origin, self.moment_shift, out=self.grasp[3:])
        return self.grasp


def grasp_maps(positions: FloatArray) -> GraspMaps:
    """The grasp maps of contacts at ``positions`` (ψ, 3) [m]; ``grasp`` is G(0)."""
    nf = 6 * len(positions)
    grasp = np.zeros((6, nf))
    for k in range(len(positions)):
        grasp[:, 6 * k : 6 * k + 6] = np.eye(6)
    force_selector = np.zeros((3, nf))
    for k, position in enumerate(positions):
        force_selector[:, 6 * k : 6 * k + 3] = np.eye(3)
        px, py, pz = position
        grasp[3:, 6 * k : 6 * k + 3] = [[0, -pz, py], [pz, 0, -px], [-py, px, 0]]
    maps = GraspMaps(
        *(grasp, force_selector, grasp[3:].copy(), np.zeros((3, nf)), np.zeros((3, 3))),
        *(np.zeros(0), np.zeros((0, 3)), np.zeros(0)),
        *(np.zeros((6, nf), order="F"), np.zeros(0)),
    )
    # vec(G(x_c)) = vec(G(0)) + S_c x_c, column-major (the solver's order), so a tick
    # writes A with two numpy calls
    maps.at_zero = _column_major(maps.at(np.zeros(3)))
    maps.slope = np.column_stack(
        [_column_major(maps.at(e)) - maps.at_zero for e in np.eye(3)]
    )
    maps.shift = np.zeros(maps.at_zero.shape)
    maps.at(np.zeros(3))  # leave G(0) in `grasp`: the relaxed problem starts from it
    maps.current_flat = maps.current.T.reshape(-1)  # a view, column-major
    assert np.shares_memory(maps.current_flat, maps.current)
    return maps


@dataclass
class NullSpaceProblem:
    """(4)–(6) in the null space of (5) and its point-contact equalities.

    F = K w₀ + N z; ``min ½ zᵀ (NᵀQN) z  s.t.  (C N) z ≤ h − (C K) w₀`` over the kept
    rows of C (a point contact's moment-only rows are implied by τ_k = 0).
    """

    a_eq: FloatArray
    """(e, 6ψ) the equalities: G₀ (forces, moments at the origin), τ_k = 0."""
    null: FloatArray
    """(6ψ, 6ψ − e) N, a basis of their kernel."""
    kept: IntArray
    """Rows of C in the problem."""
    c_rows: FloatArray
    """(r', 6ψ) the kept rows of C."""
    kept_bound: FloatArray
    """(r',) their h (written in place by the shares)."""
    c_null: FloatArray
    """(r', 6ψ − e) C N."""
    w0_and_one: FloatArray
    """(7,) (w₀, 1): w₀ the tick's wrench with its moment at the origin."""
    w0: FloatArray
    """(6,) view of :attr:`w0_and_one`."""
    h_z: FloatArray
    h_shift: FloatArray
    forces: FloatArray
    k_min_norm: FloatArray | None = None
    """(6ψ, 6) K, the Q-weighted minimum-norm solution of (5), after :meth:`reduce`."""
    c_k: FloatArray | None = None
    """(r', 6) C K, after :meth:`reduce`."""
    p_null: FloatArray | None = None
    """NᵀQN, after :meth:`reduce`."""

    def reduce(self, q_diag: FloatArray) -> None:
        """K, C K and NᵀQN for the weights Q = diag(q_diag)."""
        a_eq, null = self.a_eq, self.null
        q_inv_at = a_eq.T / q_diag[:, None]
        # the Q-weighted minimum-norm solution of (5) and τ_k = 0: only the w₀
        # columns matter (the zero moments have a zero right-hand side)
        self.k_min_norm = np.ascontiguousarray(
            (q_inv_at @ np.linalg.inv(a_eq @ q_inv_at))[:, :6]
        )
        self.c_k = np.ascontiguousarray(self.c_rows @ self.k_min_norm)
        self.p_null = np.asfortranarray(null.T @ (q_diag[:, None] * null))


def null_space_problem(
    contacts: Sequence[Constraint], rows: ContactRows, maps: GraspMaps
) -> NullSpaceProblem:
    """The null-space problem (call :meth:`NullSpaceProblem.reduce` before use).

    A contact whose moment rows admit only τ = 0 (a point contact) adds τ_k = 0 to
    the equalities; its moment-only rows are then implied and dropped: no
    degenerate bundle of tight rows.
    """
    nf = rows.matrix.shape[1]
    equalities = [maps.force_selector, maps.moment_rows_at_origin]
    kept = np.ones(len(rows.bound), dtype=bool)
    for k, (r0, r1) in enumerate(rows.ranges):
        a, b = contacts[k].a_world, contacts[k].b
        moment_only = (np.abs(a[:, :3]).max(axis=1) == 0.0) & (b == 0.0)
        if _only_zero_moment(a[moment_only, 3:]):
            zero_moment = np.zeros((3, nf))
            zero_moment[:, 6 * k + 3 : 6 * k + 6] = np.eye(3)
            equalities.append(zero_moment)
            kept[r0:r1] &= ~moment_only
    a_eq = np.vstack(equalities)
    _, sv, vt = np.linalg.svd(a_eq)
    assert sv[-1] > 1e-9, "the equalities are independent"
    null = np.ascontiguousarray(vt[a_eq.shape[0] :].T)  # N (nf, nf − n_eq)
    kept_rows = np.flatnonzero(kept)
    c_rows = np.ascontiguousarray(rows.matrix[kept_rows])
    w0_and_one = np.zeros(7)
    w0_and_one[6] = 1.0
    return NullSpaceProblem(
        *(a_eq, null, kept_rows, c_rows, rows.bound[kept_rows]),
        np.asfortranarray(c_rows @ null),
        *(w0_and_one, w0_and_one[:6], np.zeros(len(kept_rows))),
        np.zeros(len(kept_rows)),
        np.zeros(nf),
    )


@dataclass
class RelaxedProblem:
    """x = (F, s⁺, s⁻): G F + s⁺ − s⁻ = w_des, s ≥ 0, cost ½ FᵀQF + ρᵀ(s⁺ + s⁻)."""

    a: FloatArray
    """(6, 6ψ + 12) [G(x_c) I −I], Fortran order; G written per solve."""
    b: FloatArray
    """(6,) w_des of the solve."""
    p: FloatArray
    """(6ψ + 12, 6ψ + 12) the cost matrix, Fortran order (Q scaled by the shares)."""


def relaxed_problem(
    q_diag: FloatArray,
    slack_weights: FloatArray,
    rows: ContactRows,
    maps: GraspMaps,
) -> tuple[RelaxedProblem, piqp.DenseSolver]:
    """The relaxed problem at G(0) (``maps.grasp``) and its solver, set up.

    ``slack_weights`` (6,): ρ per row of (5). The solver keeps ``rows.bound``'s
    values of this moment (the caller updates it when the shares change).
    """
    nf = len(q_diag)
    n = nf + 12
    p = np.zeros((n, n))
    p[:nf, :nf] = np.diag(q_diag)
    c = np.zeros(n)
    c[nf:] = np.tile(slack_weights, 2)
    a = np.zeros((6, n), order="F")
    a[:, :nf] = maps.grasp
    a[:, nf : nf + 6] = np.eye(6)
    a[:, nf + 6 :] = -np.eye(6)
    b = np.zeros(6)
    g = np.zeros((len(rows.bound), n))
    g[:, :nf] = rows.matrix
    x_l = np.full(n, -np.inf)
    x_l[nf:] = 0.0
    h_l = np.full(len(rows.bound), -np.inf)
    solver = piqp_solver(p, c, a, b, g, h_l, rows.bound, x_l)
    return RelaxedProblem(a, b, np.asfortranarray(p)), solver


def piqp_solver(
    p: FloatArray,
    c: FloatArray,
    a: FloatArray | None,
    b: FloatArray | None,
    g: FloatArray,
    h_l: FloatArray,
    h_u: FloatArray,
    x_l: FloatArray | None,
) -> piqp.DenseSolver:
    """A dense piqp solver, set up, with the settings of the lab's QPs."""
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


def _column_major(matrix: FloatArray) -> FloatArray:
    return np.asfortranarray(matrix).T.reshape(-1).copy()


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
