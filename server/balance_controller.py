"""The paper's balancing controller (§II-B, §III-B) on top of Henze et al. IJRR 2016.

Each tick, from the measured state (ideal estimation: the simulator's base pose,
twist and joint states):

1. Pinocchio dynamics; CoM frame C at the CoM with the hip's orientation (§II-A).
2. Cartesian compliances on the interaction end-effectors give their commanded
   wrenches F_cmd = K (x_d − x) − D ẋ. The robot expects the environment to answer
   with the opposite wrench, so the interaction wrench ON the robot used in eq. (5)
   and (9) is F_int = −F_cmd — commanded, not measured, as in the paper.
3. The CoM wrench F_c: x/y part by eq. (15), F_c,b = −k_b ∇H − D ẋ_c (``giwc``),
   or by a spring to a fixed CoM (``com_compliance``, ref. [5]); z and orientation by
   impedances.
4. Wrench-distribution QP, eq. (4)–(6) (server/wrench_qp.py), for the balancing
   wrenches F_bal, with Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int (all wrenches
   ON the robot, g0 the gravity acceleration (0, 0, −9.81)).
5. Torques by eq. (7), τ = −J̄_balᵀ F_bal − J̄_intᵀ F_int, with J̄ the joint part of
   the end-effector Jacobians in CoM coordinates (v_c, q̇): J̄ = J_q − [J_com,q; 0]
   (the end-effector moves with the CoM frame when only the CoM frame moves). A
   null-space posture task and joint damping are added (ref. [5]), and τ is clamped
   to the effort limits.

Gains: in ``giwc`` mode the gradient gain is k_b = K_xy / λ_max(∇²H) at the
optimum of H for the current contacts, so that near its optimum the GIWC law is as
stiff as the ``com_compliance`` spring K_xy — the two modes compare at the same CoM
stiffness; what differs is where they pull the CoM to.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from server.contact_model import Contact
from server.errors import CommandError
from server.giwc import BalancePotential, compute_giwc
from server.robot_dynamics import RobotDynamics
from server.wrench_qp import ContactConstraint, WrenchDistributionQP

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
Mode = Literal["giwc", "com_compliance"]
MODES: tuple[str, ...] = ("giwc", "com_compliance")
GRAVITY = 9.81
PROJECTOR_PERIOD = 10
"""Ticks between refreshes of the posture task's null-space projector."""


@dataclass(frozen=True)
class BalanceGains:
    """Controller gains; every field can be set by ``POST /api/controller``."""

    com_stiffness_xy: float = 1500.0
    """K_xy [N/m]: CoM spring of ``com_compliance``; sets k_b of ``giwc``."""
    com_damping_xy: float = 600.0
    """D_c,b of eq. (15) [N·s/m]."""
    com_stiffness_z: float = 4000.0
    """[N/m]"""
    com_damping_z: float = 800.0
    """[N·s/m]"""
    orientation_stiffness: float = 600.0
    """Hip orientation spring [N·m/rad]."""
    orientation_damping: float = 80.0
    """[N·m·s/rad]"""
    hand_stiffness: float = 600.0
    """Interaction end-effector translational stiffness [N/m]."""
    hand_damping: float = 40.0
    """[N·s/m]"""
    hand_rot_stiffness: float = 10.0
    """Interaction end-effector rotational stiffness [N·m/rad]."""
    hand_rot_damping: float = 0.5
    """[N·m·s/rad]"""
    posture_stiffness: float = 40.0
    """Null-space joint stiffness [N·m/rad]."""
    posture_damping: float = 3.0
    """Null-space joint damping [N·m·s/rad]."""
    joint_damping: float = 3.0
    """Joint damping added to all joints [N·m·s/rad]."""
    max_com_force_xy: float = 400.0
    """Saturation of the horizontal CoM force [N]."""

    def updated(self, changes: dict[str, float]) -> BalanceGains:
        """A copy with ``changes`` applied; unknown names or bad values raise."""
        valid = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise CommandError(
                f"Unknown gain(s) {unknown}; valid gains: {', '.join(sorted(valid))}"
            )
        for name, value in changes.items():
            if (
                not isinstance(value, int | float)
                or not np.isfinite(value)
                or value < 0
                or value > 1e5
            ):
                raise CommandError(
                    f"Gain '{name}' must be a number in [0, 1e5], got {value!r}"
                )
        return replace(self, **{k: float(v) for k, v in changes.items()})


@dataclass(frozen=True)
class ContactParameters:
    """Contact model parameters (eq. 6) of one kind of balancing end-effector."""

    friction: float = 0.7
    """μ̃ of the linearized friction pyramid."""
    min_normal_force: float = 50.0
    """f_z,min [N] (50 N in the paper)."""
    max_normal_force: float | None = None
    """Upper load bound [N] (e.g. 100 N for a supporting hand), or none."""


FOOT_CONTACT = ContactParameters(friction=0.7, min_normal_force=50.0)
HAND_CONTACT = ContactParameters(
    friction=0.7, min_normal_force=5.0, max_normal_force=100.0
)


@dataclass
class EndEffector:
    """A frame the controller commands: balancing contact or interaction compliance."""

    name: str
    half_extents: tuple[float, float]
    kind: str
    target_position: FloatArray = field(default_factory=lambda: np.zeros(3))
    target_rotation: FloatArray = field(default_factory=lambda: np.eye(3))


class BalanceController:
    """Computes joint torques with the paper's controller; never raises in compute."""

    def __init__(
        self,
        dynamics: RobotDynamics,
        joint_names: tuple[str, ...],
        end_effectors: Sequence[EndEffector],
        effort_limits: FloatArray,
        mode: Mode = "giwc",
        gains: BalanceGains = BalanceGains(),
    ) -> None:
        self.dyn = dynamics
        self.joint_names = joint_names
        self.ee = {e.name: e for e in end_effectors}
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self._neg_limits = -self.effort_limits
        self.mode: Mode = mode
        self.gains = gains
        self.mass = dynamics.mass
        self.n = len(joint_names)
        self.qp = WrenchDistributionQP()
        self.balancing: tuple[str, ...] = ()
        self.interacting: tuple[str, ...] = ()
        self.contacts: tuple[Contact, ...] = ()
        self.potential: BalancePotential | None = None
        self.k_b = 0.0
        self.q_ref = np.zeros(self.n)
        self.com_desired = np.zeros(3)
        self.rot_desired = np.eye(3)
        self.tau = np.zeros(self.n)
        self._info: dict[str, Any] | None = {"mode": mode}
        self._last: tuple | None = None
        self._jbar = np.zeros((6 * len(self.ee), self.n))
        self._wrenches = np.zeros(6 * len(self.ee))
        self._f_int = np.zeros((len(self.ee), 6))
        self._f_c = np.zeros(6)
        self._projector = np.zeros((0, self.n))
        self._ticks_since_projector = 0
        self._fallback_target: FloatArray | None = None

    # --- configuration (called from the simulation thread) ---------------------
    def reset(
        self, q: FloatArray, balancing: Sequence[str], interacting: Sequence[str]
    ) -> None:
        """Hold the pose q (nq,): posture, CoM, hip orientation, end-effector poses."""
        self.dyn.update(q, np.zeros(self.dyn.nv))
        self.q_ref[:] = q[7:]
        self.com_desired[:] = self.dyn.com
        self.rot_desired[:] = self.dyn.base_rotation()
        for name in self.ee:
            self.ee[name].target_position = self.dyn.frame_position(name).copy()
            self.ee[name].target_rotation = self.dyn.frame_rotation(name).copy()
        self.set_contact_configuration(balancing, interacting)

    def set_contact_configuration(
        self, balancing: Sequence[str], interacting: Sequence[str]
    ) -> None:
        """New balancing set: contacts at the current frame poses, GIWC, QP setup."""
        unknown = sorted((set(balancing) | set(interacting)) - set(self.ee))
        if unknown:
            raise CommandError(
                f"Unknown end-effector(s) {unknown}; valid: {', '.join(self.ee)}"
            )
        if not balancing:
            raise CommandError("At least one balancing end-effector is needed")
        contacts = []
        for name in balancing:
            params = FOOT_CONTACT if self.ee[name].kind == "foot" else HAND_CONTACT
            rotation = self.dyn.frame_rotation(name).copy()
            if self.ee[name].kind == "foot":
                rotation = surface_aligned(rotation)
            contacts.append(
                Contact(
                    name=name,
                    position=self.dyn.frame_position(name).copy(),
                    rotation=rotation,
                    half_extents=self.ee[name].half_extents,
                    friction=params.friction,
                    min_normal_force=params.min_normal_force,
                    max_normal_force=params.max_normal_force,
                )
            )
        giwc = compute_giwc(contacts, method="fast")
        potential = BalancePotential(giwc, self.mass)
        optimum = potential.argmin()
        hessian = potential.hessian(optimum.com_xy)
        k_b = self.gains.com_stiffness_xy / max(
            float(np.linalg.eigvalsh(hessian)[-1]), 1e-12
        )
        self.qp.set_contacts([_qp_constraint(c) for c in contacts])
        self.balancing = tuple(balancing)
        self.interacting = tuple(n for n in interacting if n not in balancing)
        self.contacts = tuple(contacts)
        self.potential = potential
        self.k_b = k_b
        log.info(
            "Contact configuration %s (%d GIWC faces), interaction %s",
            self.balancing,
            giwc.A.shape[0],
            self.interacting,
        )

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise CommandError(
                f"Unknown controller mode '{mode}'; valid: {', '.join(MODES)}"
            )
        self.mode = mode  # type: ignore[assignment]

    def set_gains(self, changes: dict[str, float]) -> None:
        gains = self.gains.updated(changes)
        if "com_stiffness_xy" in changes and self.potential is not None:
            optimum = self.potential.argmin()
            hessian = self.potential.hessian(optimum.com_xy)
            self.k_b = gains.com_stiffness_xy / max(
                float(np.linalg.eigvalsh(hessian)[-1]), 1e-12
            )
        self.gains = gains

    # --- the tick ---------------------------------------------------------------
    def compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """Joint torques (n,) [N·m], Pinocchio joint order. Never raises."""
        try:
            return self._compute(q, v)
        except Exception:  # the loop must go on: hold still with safe torques
            log.exception("Balance controller failed; sending damping torques")
            self._last = None
            self._info = {"mode": self.mode, "qp_status": "error"}
            np.clip(
                -self.gains.joint_damping * 10 * v[6:],
                -self.effort_limits,
                self.effort_limits,
                out=self.tau,
            )
            return self.tau

    def _compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        t0 = time.perf_counter()
        g = self.gains
        dyn = self.dyn
        dyn.update(q, v)
        com = dyn.com.copy()
        com_vel = dyn.com_velocity
        rot_hip = dyn.base_rotation()
        omega_hip = rot_hip @ v[3:6]
        t1 = time.perf_counter()

        # 2. interaction compliances: F_cmd, and F_int = −F_cmd on the robot
        f_int = self._f_int
        w_int_at_com = np.zeros(6)
        for j, name in enumerate(self.interacting):
            ee = self.ee[name]
            twist = dyn.frame_velocity(name)
            position = dyn.frame_position(name)
            err = pin.log3(ee.target_rotation @ dyn.frame_rotation(name).T)
            f_int[j, :3] = g.hand_damping * twist[:3] - g.hand_stiffness * (
                ee.target_position - position
            )
            f_int[j, 3:] = g.hand_rot_damping * twist[3:] - g.hand_rot_stiffness * err
            w_int_at_com[:3] += f_int[j, :3]
            w_int_at_com[3:] += f_int[j, 3:] + cross3(position - com, f_int[j, :3])
        # the same total at the world origin, for the potential (eq. 9, 12)
        w_int_at_origin = w_int_at_com.copy()
        w_int_at_origin[3:] += cross3(com, w_int_at_com[:3])

        # 3. CoM wrench F_c (world axes, at the CoM)
        pot = self.potential
        assert pot is not None
        pot.update_interaction_wrench_at_origin(w_int_at_origin)
        h, grad, feasible = pot.evaluate(com[:2])
        if self.mode == "giwc":
            if feasible:
                self._fallback_target = None
                f_xy = -self.k_b * grad - g.com_damping_xy * com_vel[:2]  # eq. (15)
            else:
                f_xy = self._outside_giwc_force(pot, com, com_vel, grad)
        else:
            f_xy = (
                g.com_stiffness_xy * (self.com_desired[:2] - com[:2])
                - g.com_damping_xy * com_vel[:2]
            )
        norm = math.hypot(f_xy[0], f_xy[1])
        if norm > g.max_com_force_xy:
            f_xy = f_xy * (g.max_com_force_xy / norm)
        f_c = self._f_c
        f_c[:2] = f_xy
        f_c[2] = (
            g.com_stiffness_z * (self.com_desired[2] - com[2])
            - g.com_damping_z * com_vel[2]
        )
        rot_err = pin.log3(self.rot_desired @ rot_hip.T)
        f_c[3:] = g.orientation_stiffness * rot_err - g.orientation_damping * omega_hip
        t2 = time.perf_counter()

        # 4. QP (eq. 4–6): Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int
        w_des = f_c - w_int_at_com
        w_des[2] += self.mass * GRAVITY
        result = self.qp.solve(com, w_des)
        t3 = time.perf_counter()

        # 5. torques, eq. (7), + null-space posture + joint damping
        jbar = self._jbar
        for k, name in enumerate(self.balancing):
            dyn.joint_jacobian_com_coordinates(name, out=jbar[6 * k : 6 * k + 6])
        nb = 6 * len(self.balancing)
        for j, name in enumerate(self.interacting):
            dyn.joint_jacobian_com_coordinates(
                name, out=jbar[nb + 6 * j : nb + 6 * j + 6]
            )
        rows = nb + 6 * len(self.interacting)
        jstack = jbar[:rows]
        wrenches = self._wrenches[:rows]
        wrenches[:nb] = result.forces.ravel()
        wrenches[nb:] = f_int[: len(self.interacting)].ravel()
        tau = -(jstack.T @ wrenches)
        tau_posture = (
            g.posture_stiffness * (self.q_ref - q[7:]) - g.posture_damping * v[6:]
        )
        # N τ0 with N = I − J̄ᵀ (J̄ J̄ᵀ + λI)⁻¹ J̄: creates no end-effector wrench.
        # (J̄ J̄ᵀ + λI)⁻¹ J̄ changes with the posture only; refreshed every few ticks.
        if (
            self._ticks_since_projector >= PROJECTOR_PERIOD
            or self._projector.shape[0] != rows
        ):
            jjt = jstack @ jstack.T
            jjt.flat[:: rows + 1] += 1e-6
            self._projector = np.linalg.solve(jjt, jstack)
            self._ticks_since_projector = 0
        self._ticks_since_projector += 1
        tau += tau_posture - jstack.T @ (self._projector @ tau_posture)
        tau -= g.joint_damping * v[6:]
        np.minimum(tau, self.effort_limits, out=tau)
        np.maximum(tau, self._neg_limits, out=self.tau)
        t4 = time.perf_counter()

        self._last = (result, h, feasible, w_des, (t0, t1, t2, t3, t4))
        self._info = None
        return self.tau

    def _outside_giwc_force(
        self,
        pot: BalancePotential,
        com: FloatArray,
        com_vel: FloatArray,
        grad: FloatArray,
    ) -> FloatArray:
        """Outside the GIWC (H = inf): spring towards the argmin of H if one exists,
        else a step down the constraint violation. The target is kept until the
        CoM is back inside."""
        g = self.gains
        if self._fallback_target is None:
            optimum = pot.argmin(com[:2])
            if optimum.feasible and optimum.com_xy is not None:
                self._fallback_target = optimum.com_xy
            else:
                step = -grad / max(float(np.linalg.norm(grad)), 1e-12)
                self._fallback_target = com[:2] + 0.05 * step
        return (
            g.com_stiffness_xy * (self._fallback_target - com[:2])
            - g.com_damping_xy * com_vel[:2]
        )

    def info(self) -> dict[str, Any]:
        """Mode and diagnostics of the last tick (JSON-ready; built on demand)."""
        if self._info is not None:
            return self._info
        if self._last is None:
            return {"mode": self.mode}
        result, h, feasible, w_des, (t0, t1, t2, t3, t4) = self._last
        pot = self.potential
        com_xy = self.dyn.com[:2]
        self._info = {
            "mode": self.mode,
            "balancing": list(self.balancing),
            "interacting": list(self.interacting),
            "potential": float(h),
            "margin": pot.margin(com_xy) if pot is not None else None,
            "feasible": bool(feasible),
            "qp_status": result.status,
            "slack_norm": result.slack_norm,
            "qp_iterations": result.iterations,
            "tick_us": (t4 - t0) * 1e6,
            "dynamics_us": (t1 - t0) * 1e6,
            "potential_us": (t2 - t1) * 1e6,
            "qp_us": (t3 - t2) * 1e6,
            "torques_us": (t4 - t3) * 1e6,
            "com_force": self._f_c.tolist(),
            "com_desired": self.com_desired.tolist()
            if self.mode == "com_compliance"
            else None,
            "k_b": self.k_b,
            "contact_wrenches": {
                n: result.forces[k].tolist() for k, n in enumerate(self.balancing)
            },
            "interaction_wrenches": {
                n: self._f_int[j].tolist() for j, n in enumerate(self.interacting)
            },
        }
        return self._info


FLAT_GROUND_TILT = np.radians(5.0)
"""A sole tilted less than this from the floor is in contact with the floor [rad]."""


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """a × b for 3-vectors (np.cross costs ~50 µs per call on small arrays)."""
    return np.array(
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    )


def surface_aligned(rotation: FloatArray) -> FloatArray:
    """The contact frame of a sole on the floor: the floor's normal, the sole's yaw.

    The contact surface is the floor, not the sole's (slightly rolled) link frame:
    a 0.1° roll of the ankle must not tilt the contact wrench cone.
    """
    z_sole = rotation[:, 2]
    if np.arccos(np.clip(z_sole[2], -1.0, 1.0)) > FLAT_GROUND_TILT:
        return rotation
    x = rotation[:, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([x, cross3(z, x), z])


def _gradient_gain(potential: BalancePotential, stiffness_xy: float) -> float:
    """k_b of eq. (15) such that k_b ∇²H at the optimum of H (no interaction) has
    its largest eigenvalue equal to the CoM stiffness K_xy [N/m]."""
    saved = potential.interaction_wrench_at_origin
    potential.update_interaction(())
    optimum = potential.argmin()
    potential.update_interaction_wrench_at_origin(saved)
    if not optimum.feasible or optimum.com_xy is None:
        raise CommandError("No CoM position balances the robot on these contacts")
    largest = float(np.linalg.eigvalsh(potential.hessian(optimum.com_xy))[-1])
    return stiffness_xy / max(largest, 1e-12)


def _qp_constraint(contact: Contact) -> ContactConstraint:
    a_world, b = contact.hrep_world_axes
    return ContactConstraint(contact.name, contact.position.copy(), a_world, b)
