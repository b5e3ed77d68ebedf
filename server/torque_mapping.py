"""Joint torques from wrenches: eq. (7) plus a null-space posture task (ref. [5]).

    τ = −J̄_balᵀ F_bal − J̄_intᵀ F_int + N τ0 − D_j q̇,   N = I − J̄ᵀ P,
    P = (J̄ J̄ᵀ + λI)⁻¹ J̄,   τ0 = K_p (q_ref − q) − D_p q̇

with J̄ the joint part of the end-effector Jacobians in CoM coordinates (stacked
over the balancing and interaction end-effectors, :meth:`RobotDynamics.jbar_stacked`)
and F the wrenches ON the robot. N τ0 creates no end-effector wrench. Written as
τ = τ0 − J̄ᵀ (F + P τ0) − D_j q̇: three matrix-vector products per tick. P changes
with the posture only and is refreshed every :data:`PROJECTOR_PERIOD` ticks and on
every change of the contact configuration. τ is clamped to the effort limits.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from server.controller_config import BalanceGains
from server.robot_dynamics import RobotDynamics

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
Configuration = tuple[tuple[str, ...], tuple[str, ...]]
"""(balancing end-effectors in QP order, interaction end-effectors)."""
PROJECTOR_PERIOD = 10
"""Ticks between refreshes of the posture task's null-space projector."""
PROJECTOR_REGULARIZATION = 1e-6
"""λ of P = (J̄ J̄ᵀ + λI)⁻¹ J̄."""


class TorqueMapping:
    """Eq. (7) + posture + damping into one preallocated torque vector."""

    def __init__(self, effort_limits: FloatArray, capacity: int, n: int) -> None:
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self._neg_limits = -self.effort_limits
        self.tau = np.zeros(n)
        """Joint torques (n,) [N·m], Pinocchio joint order, of the last compute."""
        self._jstack = np.zeros((6 * capacity, n))
        self._wrenches = np.zeros(6 * capacity)
        self._tau_posture = np.zeros(n)
        self._scratch_n = np.zeros(n)
        self._layouts: dict[
            Configuration, tuple[IntArray | None, IntArray, IntArray]
        ] = {}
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
        # τ = −J̄ᵀ F + N τ0 − D_j q̇ with N = I − J̄ᵀ P, P = (J̄ J̄ᵀ + λI)⁻¹ J̄, so
        # τ = τ0 − J̄ᵀ (F + P τ0) − D_j q̇, F the stacked wrenches on the robot
        # (F_bal, F_int)
        rows_index, balancing_slots, interaction_slots = self._layout(dyn, key)
        if rows_index is None:  # every end-effector takes part: J̄ as stacked
            jstack = dyn.jbar_stacked
        else:
            jstack = self._jstack[: len(rows_index)]
            np.take(dyn.jbar_stacked, rows_index, axis=0, out=jstack)
        rows = jstack.shape[0]
        wrenches = self._wrenches[:rows]
        wrenches[balancing_slots] = balancing_wrenches.ravel()
        wrenches[interaction_slots] = interaction_wrenches.ravel()
        # τ0 = K_p (q_ref − q) − D_p q̇, the posture task
        tau_posture = self._tau_posture
        np.subtract(q_ref, q_joints, out=tau_posture)
        tau_posture *= g.posture_stiffness
        np.multiply(v_joints, g.posture_damping, out=self._scratch_n)
        tau_posture -= self._scratch_n
        # P changes with the posture only; refreshed every few ticks.
        if self.ticks_since_projector >= PROJECTOR_PERIOD or key != self._projector_key:
            jjt = jstack @ jstack.T
            jjt.flat[:: rows + 1] += PROJECTOR_REGULARIZATION
            self._projector = np.linalg.solve(jjt, jstack)
            self._projector_key = key
            self.ticks_since_projector = 0
        self.ticks_since_projector += 1
        y = self._projector @ tau_posture
        y += wrenches
        tau = self.tau
        np.dot(jstack.T, y, out=tau)
        np.subtract(tau_posture, tau, out=tau)
        np.multiply(v_joints, g.joint_damping, out=self._scratch_n)
        tau -= self._scratch_n
        np.minimum(tau, self.effort_limits, out=tau)
        np.maximum(tau, self._neg_limits, out=tau)
        return tau

    def _layout(
        self, dyn: RobotDynamics, key: Configuration
    ) -> tuple[IntArray | None, IntArray, IntArray]:
        """Rows of J̄ for (balancing contacts, interaction end-effectors) and where
        their wrenches go in the stacked wrench vector; cached per configuration.

        Rows keep the dynamics' end-effector order (the null-space projector does
        not depend on the row order); ``None`` when that is every row, as stacked.
        """
        layout = self._layouts.get(key)
        if layout is None:
            qp_contacts, interacting = key
            index = dyn.index
            blocks = sorted(index[n] for n in (*qp_contacts, *interacting))
            slot = {b: i for i, b in enumerate(blocks)}

            def slots(names: tuple[str, ...]) -> IntArray:
                starts = [6 * slot[index[n]] for n in names]
                return (np.array(starts, dtype=np.intp)[:, None] + np.arange(6)).ravel()

            rows_index = None
            if blocks != list(range(len(index))):
                rows_index = (6 * np.array(blocks)[:, None] + np.arange(6)).ravel()
            layout = (rows_index, slots(qp_contacts), slots(interacting))
            self._layouts[key] = layout
        return layout
