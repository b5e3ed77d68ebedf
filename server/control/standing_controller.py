"""A first standing controller: contact-consistent gravity compensation + joint PD.

Plain gravity compensation (τ = g_joints) lets TALOS fall: the base is
unactuated, so its weight must be carried by the feet. Here the base rows of the
gravity vector are balanced by foot wrenches, the minimum-norm solution of
``J_c,baseᵀ F = g_base``, and the joint torques are the rest of eq. (1) in statics:

    τ = g_joints − J_c,jointsᵀ F + K_p (q_ref − q) − K_d q̇.

The balancing controller (server/control/balance_controller.py) does this properly with the
wrench-distribution QP of the paper; this one is the fallback and the baseline for
the foundation tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics


@dataclass(frozen=True)
class StandingGains:
    """Joint impedance gains of the standing controller."""

    stiffness_legs: float = 400.0
    """[N·m/rad]"""
    stiffness_upper: float = 60.0
    """Torso, arms, head [N·m/rad]."""
    damping_ratio: float = 0.08
    """K_d = damping_ratio · K_p [N·m·s/rad]."""


class StandingController:
    """τ from contact-consistent gravity compensation plus joint impedance."""

    mode = "standing"

    def __init__(
        self,
        dynamics: RobotDynamics,
        joint_names: tuple[str, ...],
        feet: tuple[str, ...],
        effort_limits: FloatArray,
        gains: StandingGains = StandingGains(),
    ) -> None:
        self.dyn = dynamics
        self.feet = feet
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        legs = np.array(["leg" in name for name in joint_names])
        self.kp = np.where(legs, gains.stiffness_legs, gains.stiffness_upper)
        self.kd = gains.damping_ratio * self.kp
        self.q_ref = np.zeros(len(joint_names))
        self.tau = np.zeros(len(joint_names))
        self._jc = np.zeros((6 * len(feet), dynamics.nv))

    def reset(self, q: FloatArray) -> None:
        """Hold the joint angles of configuration q (nq,)."""
        self.q_ref[:] = q[7:]

    def compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """Joint torques (n,) [N·m] at state (q, v), Pinocchio order, clamped."""
        dyn = self.dyn
        dyn.update(q, v)
        for k, foot in enumerate(self.feet):
            self._jc[6 * k : 6 * k + 6] = dyn.frame_jacobian(foot)
        g = dyn.compute_gravity()
        # Contact wrenches that carry the base: J_c,baseᵀ F = g_base, min-norm
        # F = A ᵀ (A Aᵀ)⁻¹ g_base with A = J_c,baseᵀ (6, 6k).
        a = self._jc[:, :6].T
        forces = a.T @ np.linalg.solve(a @ a.T, g[:6])
        tau = g[6:] - self._jc[:, 6:].T @ forces
        tau += self.kp * (self.q_ref - q[7:]) - self.kd * v[6:]
        np.clip(tau, -self.effort_limits, self.effort_limits, out=self.tau)
        return self.tau

    def info(self) -> dict[str, object]:
        return {"mode": self.mode}
