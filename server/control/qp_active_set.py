"""The wrench QP's active-set shortcut: most ticks need no QP solver at all.

Between ticks the set of tight contact rows of the null-space QP of
server/control/wrench_qp.py (``min ½ zᵀ(NᵀQN)z  s.t.  (C N) z ≤ h − (C K) w₀``) rarely
changes. Each tick first tries the last piqp solution's active set S: the KKT
system of the z-QP with S tight (factored once per S and Q) gives a candidate that
is the exact optimum iff it satisfies every row and every multiplier is ≥ 0 — both
checked (the QP is strictly convex). Standing on two feet S is empty and F = F_def.
Only when the check fails (S changed, or a new Q while contacts switch) does piqp
run. The candidate, its row violations and multipliers are affine in w₀, so the
check and F cost one (r + |S| + 6ψ) × 7 matrix-vector product per tick
(:class:`TickMap`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from server.core.types import FloatArray

IntArray = npt.NDArray[np.intp]

PRIMAL_TOLERANCE = 1e-9
"""Largest row violation an active-set solution may have [N] (piqp: ~1e-8)."""
DUAL_TOLERANCE = 1e-10
"""Most negative multiplier an active-set solution may have."""
KKT_TOLERANCE = 1e-8
"""Largest entry of KKT·KKT⁻¹ − I accepted when factoring an active set."""


class TickMap(NamedTuple):
    """The active-set candidate of one tick as an affine map of w₀ (6,):
    ``values = table @ (w₀, 1)``, read through three views."""

    table: FloatArray
    """(r + k + 6ψ, 7): the slopes on w₀, then the constant term."""
    values: FloatArray
    """(r + k + 6ψ,) written each tick."""
    violations: FloatArray
    """(r,) view: C N z − h_z [N], ≤ 0 where the contact rows hold."""
    multipliers: FloatArray
    """(k,) view: λ of the active rows, ≥ 0 at the optimum."""
    forces: FloatArray
    """(ψ, 6) view: F = K w₀ + N z [N, N·m]."""


class ActiveSetShortcut:
    """The last active set's candidate optimum of the null-space QP, checked."""

    def __init__(self) -> None:
        self._active = np.zeros(0, dtype=np.intp)
        """Rows of the null-space QP tight at piqp's last solution (the guess)."""
        self._active_map: FloatArray | None = None
        """(n + k, k): (z, λ) of the candidate per unit h_S (KKT inverse columns)."""
        self._tick_map: TickMap | None = None

    def set_problem(
        self,
        p_null: FloatArray,
        c_null: FloatArray,
        c_k: FloatArray,
        h: FloatArray,
        k_min_norm: FloatArray,
        null: FloatArray,
    ) -> None:
        """The null-space QP (new contacts or new weights Q): NᵀQN, C N, C K, h
        (read when the tick map is built), K and N; the guess is refactored."""
        self._p_null, self._c_null, self._c_k = p_null, c_null, c_k
        self._h_kept, self._k_min_norm, self._null = h, k_min_norm, null
        self.take(self._active)

    def take(self, active: IntArray) -> None:
        """Take ``active`` as the active-set guess; factor its KKT system once.

        With the rows S held tight, [[NᵀQN, G_Sᵀ], [G_S, 0]] (z, λ) = (0, h_S)
        gives the candidate optimum, linear in h_S: its inverse is kept while S
        and Q stay, and folded into :meth:`_build_tick_map`.
        """
        self._active = active
        self._active_map = None
        self._tick_map = None
        g = self._c_null
        n, k = g.shape[1], len(active)
        if k == 0:  # the candidate is z = 0: F = F_def
            self._build_tick_map()
            return
        if k > n:  # degenerate
            return
        kkt = np.zeros((n + k, n + k))
        kkt[:n, :n] = self._p_null
        g_s = g[active]
        kkt[:n, n:] = g_s.T
        kkt[n:, :n] = g_s
        try:
            inverse = np.linalg.inv(kkt)
        except np.linalg.LinAlgError:  # dependent rows: piqp decides
            return
        if not np.all(np.isfinite(inverse)) or (
            np.abs(kkt @ inverse - np.eye(n + k)).max() > KKT_TOLERANCE
        ):
            return
        self._active_map = np.ascontiguousarray(inverse[:, n:])
        self._build_tick_map()

    def _build_tick_map(self) -> None:
        """The active-set candidate as one affine map of w₀ (see :class:`TickMap`).

        With h_z = h − C K w₀ and h_S its active rows, the candidate is
        z = Z h_S, λ = M h_S (the KKT inverse), so the row violations
        C N z − h_z, the multipliers λ and the wrenches F = K w₀ + N z are all
        affine in w₀: stacked, one matrix-vector product per tick.
        """
        active, ck, h = self._active, self._c_k, self._h_kept
        k_min_norm, null, c_null = self._k_min_norm, self._null, self._c_null
        rows, k, nf = len(h), len(active), k_min_norm.shape[0]
        n = c_null.shape[1]
        table = np.zeros((rows + k + nf, 7))
        table[:rows, :6] = ck  # with z = 0: violations C K w₀ − h, F = K w₀
        table[:rows, 6] = -h
        table[rows + k :, :6] = k_min_norm
        if k:
            assert self._active_map is not None
            # h_S = h[S] − (C K)[S] w₀ as a (k, 7) map of (w₀, 1)
            h_s = np.empty((k, 7))
            np.negative(ck[active], out=h_s[:, :6])
            h_s[:, 6] = h[active]
            z_and_multipliers = self._active_map @ h_s  # (n + k, 7)
            z = z_and_multipliers[:n]
            table[:rows] += c_null @ z
            table[rows : rows + k] = z_and_multipliers[n:]
            table[rows + k :] += null @ z
        values = np.zeros(rows + k + nf)
        self._tick_map = TickMap(
            table,
            values,
            values[:rows],
            values[rows : rows + k],
            values[rows + k :].reshape(-1, 6),
        )

    def solution(self, w0_and_one: FloatArray) -> FloatArray | None:
        """F (ψ, 6) if the last solution's active set is still optimal for w₀
        (``w0_and_one`` (7,) = (w₀, 1)), a view of the tick map's values (copy it
        to keep it), else None.

        The candidate of :meth:`take` is the optimum (the QP is
        strictly convex) iff every row holds (G z ≤ h) and every λ ≥ 0 — both
        checked, else None and piqp solves. With S empty the candidate is z = 0,
        i.e. F = F_def, whenever F_def satisfies the contact model. An exact
        solution, cheaper than one interior-point iteration.
        """
        tick = self._tick_map
        if tick is None:
            return None
        np.dot(tick.table, w0_and_one, out=tick.values)
        violation = tick.violations  # argmax/argmin: cheaper than max()/min()
        # "not <=" rather than ">": a NaN (from a NaN w₀) is refused, not passed
        if not violation[violation.argmax()] <= PRIMAL_TOLERANCE:
            return None
        multipliers = tick.multipliers
        if len(multipliers) and not (
            multipliers[multipliers.argmin()] >= -DUAL_TOLERANCE
        ):
            return None
        return tick.forces
