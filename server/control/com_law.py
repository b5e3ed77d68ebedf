"""The CoM wrench F_c of the balancing controller: eq. (15) and its companions.

The horizontal force comes from one of

* ``giwc`` (the paper, eq. 15): ``F_c,b = −k_b ∇H − D ẋ_c`` — down the balance
  potential H of the current contacts;
* ``com_compliance`` (ref. [5]): a spring–damper to a fixed desired CoM;
* outside the GIWC (H = ∞, no gradient to follow): a spring to the argmin of H, or
  a step down the constraint violation if H has none (:func:`outside_giwc_target`);

saturated at ``max_com_force_xy``. The vertical force and the hip orientation are
impedances (:func:`upright_wrench`). All in world axes, moments about the CoM, in
plain floats: a few µs per tick.

The gradient gain k_b is chosen so that near its optimum the GIWC law is as stiff as
the ``com_compliance`` spring (:func:`gradient_gain`): the two modes compare at the
same CoM stiffness and differ in where they pull the CoM to.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from server.control.config import BalanceGains
from server.core.errors import ControlError
from server.core.types import FloatArray
from server.stability.balance_potential import BalancePotential

OUTSIDE_STEP = 0.05
"""Step down the constraint violation when H has no minimizer [m]."""


def giwc_force_xy(
    grad: FloatArray, vx: float, vy: float, k_b: float, damping: float
) -> tuple[float, float]:
    """Eq. (15): −k_b ∇H − D ẋ_c [N], ∇H (2,) [1/(N·m)], velocity [m/s]."""
    gx, gy = grad.tolist()
    return (-k_b * gx - damping * vx, -k_b * gy - damping * vy)


def spring_force_xy(
    target_xy: FloatArray,
    cx: float,
    cy: float,
    vx: float,
    vy: float,
    stiffness: float,
    damping: float,
) -> tuple[float, float]:
    """K (x_d − x_c) − D ẋ_c in x and y [N] (ref. [5]; also outside the GIWC)."""
    tx, ty = float(target_xy[0]), float(target_xy[1])
    return (
        stiffness * (tx - cx) - damping * vx,
        stiffness * (ty - cy) - damping * vy,
    )


def outside_giwc_target(
    potential: BalancePotential, com_xy: FloatArray, grad: FloatArray
) -> FloatArray:
    """Where to pull a CoM outside the GIWC (2,) [m]: the argmin of H if it exists,
    else :data:`OUTSIDE_STEP` down the constraint violation. The caller keeps it
    until the CoM is back inside."""
    optimum = potential.argmin(com_xy)
    if optimum.feasible and optimum.com_xy is not None:
        return optimum.com_xy
    step = -grad / max(float(np.linalg.norm(grad)), 1e-12)
    return com_xy + OUTSIDE_STEP * step


def saturate_xy(fx: float, fy: float, limit: float) -> tuple[float, float]:
    """(fx, fy) scaled down to norm ``limit`` [N] if longer."""
    norm = math.hypot(fx, fy)
    if norm > limit:
        scale = limit / norm
        return (fx * scale, fy * scale)
    return (fx, fy)


def upright_wrench(
    gains: BalanceGains,
    z_desired: float,
    cz: float,
    vz: float,
    rot_desired: FloatArray,
    rot_hip: FloatArray,
    omega_hip_base: FloatArray,
) -> tuple[float, float, float, float]:
    """(f_z [N], moment (3) [N·m]): the CoM height and hip orientation impedances
    (roll and pitch with ``orientation_*``, yaw with the softer ``yaw_*``).

    ``rot_hip`` (3, 3) world-from-hip, ``omega_hip_base`` (3,) its angular velocity
    in the hip frame (Pinocchio's free-flyer convention); the rotation error is
    log(R_d Rᵀ) in world axes.
    """
    g = gains
    fz = g.com_stiffness_z * (z_desired - cz) - g.com_damping_z * vz
    # np.dot: half the call overhead of @ on 3 × 3
    ex, ey, ez = pin.log3(np.dot(rot_desired, rot_hip.T)).tolist()
    wx, wy, wz = np.dot(rot_hip, omega_hip_base).tolist()  # world axes
    ko, do = g.orientation_stiffness, g.orientation_damping
    mz = g.yaw_stiffness * ez - g.yaw_damping * wz
    return (fz, ko * ex - do * wx, ko * ey - do * wy, mz)


def optimum_curvature(potential: BalancePotential) -> float:
    """The largest eigenvalue of ∇²H at the optimum of H without interaction
    [1/(N·m²)]: fixed for a potential (its GIWC), whatever the load."""
    saved = potential.interaction_wrench_at_origin
    potential.update_interaction(())
    try:
        optimum = potential.argmin()
        if not optimum.feasible or optimum.com_xy is None:
            raise ControlError("No CoM position balances the robot on these contacts")
        # the Hessian too without interaction (evaluated after restoring it, a
        # configuration set under a load got a gain 25 times too small)
        return float(np.linalg.eigvalsh(potential.hessian(optimum.com_xy))[-1])
    finally:
        potential.update_interaction_wrench_at_origin(saved)


def gradient_gain(
    potential: BalancePotential, stiffness_xy: float, curvature: float | None = None
) -> float:
    """k_b of eq. (15) such that k_b ∇²H at the optimum of H (no interaction) has
    its largest eigenvalue equal to the CoM stiffness K_xy [N/m]; ``curvature``:
    :func:`optimum_curvature` of ``potential`` if already known (it costs an
    argmin, ≈ 1.6 ms)."""
    largest = optimum_curvature(potential) if curvature is None else curvature
    return stiffness_xy / max(largest, 1e-12)
