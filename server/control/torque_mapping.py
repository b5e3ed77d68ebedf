"""Joint torques from wrenches: eq. (7) plus a null-space posture task (ref. [5]).

    τ = −J̄_balᵀ F_bal − J̄_intᵀ F_int + N τ0 − D_j q̇,   N = I − J̄ᵀ P,
    P = (J̄ J̄ᵀ + λI)⁻¹ J̄,   τ0 = K_p (q_ref − q) − D_p q̇

with J̄ the joint part of the end-effector Jacobians in CoM coordinates (stacked
over the balancing and interaction end-effectors, :meth:`RobotDynamics.jbar_stacked`)
and F the wrenches ON the robot. N τ0 creates no end-effector wrench. Written as
τ = τ0 − J̄ᵀ (F + P τ0) − D_j q̇. P changes with the posture only and is refreshed
every :data:`PROJECTOR_PERIOD` ticks and on every change of the contact
configuration. τ is clamped to the effort limits.

**Two matrix-vector products per tick.** J̄ᵀ y is never formed from J̄: since
J̄ = J_q − [J_com,q; 0] per end-effector, J̄ᵀ y = J_qᵀ y − J_com,qᵀ Σ_k y_k,lin, i.e.
the joint columns of the stacked Jacobians (frames, then J_com) of
:attr:`RobotDynamics.jacobians` times E y, with E the constant map that puts each
end-effector's y_k in its frame's rows and −Σ_k y_k,lin in the J_com rows. Everything
before that product is linear in u = (F_bal, F_int, q_ref − q, q̇) with a matrix that
changes only with P, the gains and the configuration:

    (−E (F + P τ0),  τ0 − D_j q̇) = M u,   τ = J_jointsᵀ (M u)_frames + (M u)_posture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg.lapack import dposv

from server.control.config import BalanceGains
from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics

IntArray = npt.NDArray[np.intp]
Configuration = tuple[tuple[str, ...], tuple[str, ...]]
"""(balancing end-effectors in QP order, interaction end-effectors)."""
PROJECTOR_PERIOD = 10
"""Ticks between refreshes of the posture task's null-space projector."""
PROJECTOR_REGULARIZATION = 1e-6
"""λ of P = (J̄ J̄ᵀ + λI)⁻¹ J̄."""


@dataclass
class _Layout:
    """Buffers and constant maps of one contact configuration (r end-effectors)."""

    rows_index: IntArray | None
    """Rows of the stacked J̄ (6k, n) taking part, in the dynamics' end-effector
    order; None when that is every row."""
    wrench_map: FloatArray
    """(6k + 3, 6r) −E S: the input wrenches (F_bal, F_int) into the stacked
    Jacobians' rows, the CoM correction included."""
    spread: FloatArray
    """(6k + 3, 6r) E: per-end-effector rows (J̄'s row order) into the stacked
    Jacobians' rows."""
    matrix: FloatArray
    """(6k + 3 + n, 6r + 2n) M, rebuilt with the projector."""
    inputs: FloatArray
    """(6r + 2n,) u = (F_bal, F_int, q_ref − q, q̇)."""
    balancing: FloatArray
    """(ψ, 6) view of ``inputs``."""
    interaction: FloatArray
    """(k_int, 6) view of ``inputs``."""
    error: FloatArray
    """(n,) view of ``inputs``: q_ref − q."""
    velocity: FloatArray
    """(n,) view of ``inputs``: q̇."""
    mixed: FloatArray
    """(6k + 3 + n,) M u."""
    frames: FloatArray
    """(6k + 3,) view of ``mixed``: −E (F + P τ0)."""
    posture: FloatArray
    """(n,) view of ``mixed``: τ0 − D_j q̇."""
    joint_jacobians_t: FloatArray
    """(n, 6k + 3) view: the joint columns of :attr:`RobotDynamics.jacobians`, ᵀ."""
    spread_projector: FloatArray
    """(6k + 3, n) E P."""
    posture_gains: FloatArray
    """(2, 1) (−K_p, D_p)."""
    p_blocks: FloatArray
    """(6k + 3, 2, n) view of ``matrix``: (−K_p E P, D_p E P)."""
    gains: BalanceGains | None = None
    """The gains ``matrix`` was written for."""


class TorqueMapping:
    """Eq. (7) + posture + damping into one preallocated torque vector."""

    def __init__(self, effort_limits: FloatArray, capacity: int, n: int) -> None:
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self._neg_limits = -self.effort_limits
        self.tau = np.zeros(n)
        """Joint torques (n,) [N·m], Pinocchio joint order, of the last compute."""
        self._n = n
        self._jstack = np.zeros((6 * capacity, n))
        self._layouts: dict[Configuration, _Layout] = {}
        self._key: Configuration = ((), ())
        self._layout: _Layout | None = None
        self._projector_key: Configuration | None = None
        self._projector = np.zeros((0, n))
        self.ticks_since_projector = 0

    def compute(
        self,
        dyn: RobotDynamics,
        key: Configuration,
        balancing_wrenches: FloatArray,
        interaction_wrenches: FloatArray,
        q_ref: FloatArray,
        q_joints: FloatArray,
        v_joints: FloatArray,
        g: BalanceGains,
    ) -> FloatArray:
        """τ (n,) [N·m] for wrenches ON the robot: balancing (ψ, 6) in the order of
        ``key[0]``, interaction (k, 6) in the order of ``key[1]``."""
        layout = self._layout
        last = self._key
        if layout is None or key[0] is not last[0] or key[1] is not last[1]:
            layout = self._layout_of(dyn, key)
        if g is not layout.gains:
            self._set_gains(layout, g, key)
        # P changes with the posture only; refreshed every few ticks.
        if self.ticks_since_projector >= PROJECTOR_PERIOD or key != self._projector_key:
            self._refresh(dyn, key, layout)
        self.ticks_since_projector += 1
        layout.balancing[:] = balancing_wrenches
        layout.interaction[:] = interaction_wrenches
        np.subtract(q_ref, q_joints, out=layout.error)
        layout.velocity[:] = v_joints
        # (−E (F + P τ0), τ0 − D_j q̇) with τ0 = K_p (q_ref − q) − D_p q̇
        np.dot(layout.matrix, layout.inputs, out=layout.mixed)
        tau = self.tau
        np.dot(layout.joint_jacobians_t, layout.frames, out=tau)  # −J̄ᵀ (F + P τ0)
        tau += layout.posture
        np.minimum(tau, self.effort_limits, out=tau)
        np.maximum(tau, self._neg_limits, out=tau)
        return tau

    def _refresh(self, dyn: RobotDynamics, key: Configuration, layout: _Layout) -> None:
        """P = (J̄ J̄ᵀ + λI)⁻¹ J̄ at the current posture, and M's P blocks with it."""
        if layout.rows_index is None:  # every end-effector takes part: J̄ as stacked
            jstack = dyn.jbar_stacked
        else:
            jstack = self._jstack[: len(layout.rows_index)]
            np.take(dyn.jbar_stacked, layout.rows_index, axis=0, out=jstack)
        rows = jstack.shape[0]
        jjt = np.dot(jstack, jstack.T)
        jjt.flat[:: rows + 1] += PROJECTOR_REGULARIZATION
        # Cholesky (J̄ J̄ᵀ + λI is positive definite): one LAPACK call, half the
        # time of np.linalg.solve's LU at this size
        _, projector, info = dposv(jjt, jstack)
        if info != 0:  # not positive definite in floating point (NaN in J̄)
            projector = np.linalg.solve(jjt, jstack)
        self._projector = projector
        self._projector_key = key
        self.ticks_since_projector = 0
        self._write_projector_blocks(layout)

    def _write_projector_blocks(self, layout: _Layout) -> None:
        """M's columns on (q_ref − q, q̇) in the frame rows: −E P (K_p, −D_p)."""
        spread_projector = layout.spread_projector
        np.dot(layout.spread, self._projector, out=spread_projector)  # E P
        np.multiply(
            spread_projector[:, None, :], layout.posture_gains, out=layout.p_blocks
        )

    def _set_gains(self, layout: _Layout, g: BalanceGains, key: Configuration) -> None:
        """M's gain-dependent parts: the posture rows τ0 − D_j q̇ and the P blocks."""
        layout.gains = g
        n = self._n
        layout.posture_gains[:] = ((-g.posture_stiffness,), (g.posture_damping,))
        posture = layout.matrix[layout.spread.shape[0] :]
        posture[:] = 0.0
        cols = layout.wrench_map.shape[1] + np.arange(n)
        posture[np.arange(n), cols] = g.posture_stiffness
        posture[np.arange(n), cols + n] = -(g.posture_damping + g.joint_damping)
        if key == self._projector_key:  # else the refresh that follows writes them
            self._write_projector_blocks(layout)

    def _layout_of(self, dyn: RobotDynamics, key: Configuration) -> _Layout:
        """The buffers and maps of (balancing contacts, interaction end-effectors);
        cached per configuration.

        J̄'s rows keep the dynamics' end-effector order (the null-space projector
        does not depend on the row order).
        """
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._new_layout(dyn, key)
            self._layouts[key] = layout
        self._key = key
        self._layout = layout
        return layout

    def _new_layout(self, dyn: RobotDynamics, key: Configuration) -> _Layout:
        qp_contacts, interacting = key
        index, n = dyn.index, self._n
        k = len(index)
        blocks = sorted(index[name] for name in (*qp_contacts, *interacting))
        r = len(blocks)
        rows_index = None
        if blocks != list(range(k)):
            rows_index = (6 * np.array(blocks)[:, None] + np.arange(6)).ravel()
        # E: slot i (block b) -> the frame rows of b, and −its force to the J_com rows
        spread = np.zeros((6 * k + 3, 6 * r))
        for i, b in enumerate(blocks):
            spread[6 * b : 6 * b + 6, 6 * i : 6 * i + 6] = np.eye(6)
            spread[6 * k :, 6 * i : 6 * i + 3] = -np.eye(3)
        slot = {b: i for i, b in enumerate(blocks)}
        wrench_map = np.zeros((6 * k + 3, 6 * r))
        for p, name in enumerate((*qp_contacts, *interacting)):
            s = slot[index[name]]
            wrench_map[:, 6 * p : 6 * p + 6] = -spread[:, 6 * s : 6 * s + 6]
        matrix = np.zeros((6 * k + 3 + n, 6 * r + 2 * n))
        matrix[: 6 * k + 3, : 6 * r] = wrench_map
        # both P blocks of M as one (6k + 3, 2, n) view: one multiply writes them
        p_blocks = matrix[: 6 * k + 3, 6 * r :].reshape(6 * k + 3, 2, n)
        assert np.shares_memory(p_blocks, matrix)
        inputs = np.zeros(6 * r + 2 * n)
        psi = len(qp_contacts)
        mixed = np.zeros(6 * k + 3 + n)
        return _Layout(
            rows_index=rows_index,
            wrench_map=wrench_map,
            spread=spread,
            matrix=matrix,
            inputs=inputs,
            balancing=inputs[: 6 * psi].reshape(psi, 6),
            interaction=inputs[6 * psi : 6 * r].reshape(r - psi, 6),
            error=inputs[6 * r : 6 * r + n],
            velocity=inputs[6 * r + n :],
            mixed=mixed,
            frames=mixed[: 6 * k + 3],
            posture=mixed[6 * k + 3 :],
            joint_jacobians_t=dyn.jacobians[:, 6:].T,
            spread_projector=np.zeros((6 * k + 3, n)),
            posture_gains=np.zeros((2, 1)),
            p_blocks=p_blocks,
        )
