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

from server.balance_potential import BalancePotential
from server.contact_model import Contact
from server.contact_switching import ContactSwitch
from server.errors import CommandError
from server.giwc import compute_giwc, stance_normalization
from server.robot_dynamics import RobotDynamics
from server.wrench_qp import ContactConstraint, WrenchDistributionQP

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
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
# TALOS's arms (elbow 17.9 N·m, wrists 3-6.6 N·m) saturate well before the paper's
# 100 N hand threshold: a supporting hand is capped at 60 N, with friction 0.5.
HAND_CONTACT = ContactParameters(
    friction=0.5, min_normal_force=5.0, max_normal_force=60.0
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
        self._interacting: tuple[str, ...] = ()
        self.contacts: tuple[Contact, ...] = ()
        self.potential: BalancePotential | None = None
        self.k_b = 0.0
        self.q_ref = np.zeros(self.n)
        self.com_desired = np.zeros(3)
        self.rot_desired = np.eye(3)
        self.tau = np.zeros(self.n)
        self._info: dict[str, Any] | None = {"mode": mode}
        self._last: tuple | None = None
        n_ee = len(self.ee)
        # per-tick buffers (written in place)
        self._jstack = np.zeros((6 * n_ee, self.n))
        self._wrenches = np.zeros(6 * n_ee)
        self._f_int = np.zeros((n_ee, 6))
        self._f_c = np.zeros(6)
        self._w_des = np.zeros(6)
        self._w_int_at_origin = np.zeros(6)
        self._int_position = np.zeros((n_ee, 3))
        self._int_error = np.zeros((n_ee, 6))
        self._int_damping = np.zeros((n_ee, 6))
        self._int_stiffness = np.zeros((n_ee, 6))
        self._int_rows = np.zeros(0, dtype=np.intp)
        self._tau_posture = np.zeros(self.n)
        self._scratch_n = np.zeros(self.n)
        self._gains_of_derived: BalanceGains | None = None
        self._layouts: dict[tuple[tuple[str, ...], tuple[str, ...]], tuple] = {}
        self._projector_key: tuple | None = None
        self._projector = np.zeros((0, self.n))
        self.switch: ContactSwitch | None = None
        self.last_switch: ContactSwitch | None = None
        self._switch_union: tuple[str, ...] = ()
        self._switch_joining = np.zeros(0, dtype=bool)
        self._switch_target: tuple[list[Contact], BalancePotential] | None = None
        self._last_contacts: tuple[str, ...] = ()
        self.surface_normals: dict[str, FloatArray] = {}
        """End-effector -> measured contact normal into the robot (from MuJoCo)."""
        self.candidates: dict[tuple[str, ...], BalancePotential] = {}
        """Potentials of candidate configurations (for display and switching)."""
        self._ticks_since_projector = 0
        self._fallback_target: FloatArray | None = None

    # --- configuration (called from the simulation thread) ---------------------
    @property
    def interacting(self) -> tuple[str, ...]:
        """End-effectors under an interaction compliance (not balancing)."""
        return self._interacting

    @interacting.setter
    def interacting(self, names: Sequence[str]) -> None:
        self._interacting = tuple(names)
        self._int_rows = np.array(
            [self.dyn.index[n] for n in self._interacting], dtype=np.intp
        )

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

    def make_contacts(self, names: Sequence[str]) -> list[Contact]:
        """Contact models (eq. 6) of end-effectors at their current frame poses."""
        unknown = sorted(set(names) - set(self.ee))
        if unknown:
            raise CommandError(
                f"Unknown end-effector(s) {unknown}; valid: {', '.join(self.ee)}"
            )
        contacts = []
        feet = [n for n in names if self.ee[n].kind == "foot"]
        poses = regularized_ground_poses(
            {
                n: (
                    self.dyn.frame_position(n).copy(),
                    self.dyn.frame_rotation(n).copy(),
                )
                for n in feet
            }
        )
        for name in names:
            params = FOOT_CONTACT if self.ee[name].kind == "foot" else HAND_CONTACT
            position = self.dyn.frame_position(name).copy()
            rotation = self.dyn.frame_rotation(name).copy()
            if name in poses:
                position, rotation = poses[name]
            elif self.ee[name].kind == "hand" and name in self.surface_normals:
                rotation = frame_from_normal(self.surface_normals[name], rotation)
            contacts.append(
                Contact(
                    name=name,
                    position=position,
                    rotation=rotation,
                    half_extents=self.ee[name].half_extents,
                    friction=params.friction,
                    min_normal_force=params.min_normal_force,
                    max_normal_force=params.max_normal_force,
                )
            )
        return contacts

    def potential_of(self, contacts: Sequence[Contact]) -> BalancePotential:
        """H (eq. 13) on the GIWC (eq. 8) of these contacts.

        The GIWC is computed in the stance's own heading (feet axis-aligned) and
        rotated back: exact, since the normalized GIWC turns with the stance, and
        it keeps cdd's floating point away from almost-axis-aligned generators, on
        which it drops faces (a sole yawed by 0.02° lost 6 of its 16).
        """
        feet = [
            c for c in contacts if c.name in self.ee and self.ee[c.name].kind == "foot"
        ]
        yaw = 0.0
        if feet:
            yaws = [math.atan2(c.rotation[1, 0], c.rotation[0, 0]) for c in feet]
            yaw = math.atan2(float(np.mean(np.sin(yaws))), float(np.mean(np.cos(yaws))))
        if abs(yaw) < 1e-12:
            return BalancePotential(compute_giwc(contacts, method="fast"), self.mass)
        ref, length = stance_normalization(contacts)
        rot = _yaw_matrix(-yaw)
        canonical = [
            replace(
                c,
                position=ref + rot @ (c.position - ref),
                rotation=_clean_rotation(rot @ c.rotation),
            )
            for c in contacts
        ]
        giwc = compute_giwc(
            canonical, method="fast", reference_point=ref, characteristic_length=length
        )
        # with R = Rz(yaw), A_world = A blockdiag(Rᵀ, Rᵀ)
        back = _yaw_matrix(yaw)
        a = np.hstack([giwc.A[:, :3] @ back.T, giwc.A[:, 3:] @ back.T])
        a.flags.writeable = False
        # keep only what is rotated back: the H-rep (summands/generators stay in the
        # canonical frame, so they are dropped rather than left inconsistent)
        names = {f.name for f in fields(giwc)}
        extra = {k: None for k in ("vrep", "inner_generators") if k in names}
        giwc = replace(
            giwc,
            A=a,
            contact_names=tuple(c.name for c in contacts),
            summands=(),
            **extra,
        )
        return BalancePotential(giwc, self.mass)

    def set_contact_configuration(
        self,
        balancing: Sequence[str],
        interacting: Sequence[str],
        prepared: tuple[list[Contact], BalancePotential] | None = None,
    ) -> None:
        """New balancing set: contacts at the current frame poses, GIWC, QP setup."""
        unknown = sorted((set(balancing) | set(interacting)) - set(self.ee))
        if unknown:
            raise CommandError(
                f"Unknown end-effector(s) {unknown}; valid: {', '.join(self.ee)}"
            )
        if not balancing:
            raise CommandError("At least one balancing end-effector is needed")
        if prepared is None:
            contacts = self.make_contacts(balancing)
            potential = self.potential_of(contacts)
        else:
            contacts, potential = prepared
        k_b = _gradient_gain(potential, self.gains.com_stiffness_xy)
        self.qp.set_contacts([_qp_constraint(c) for c in contacts])
        self.balancing = tuple(balancing)
        self.interacting = tuple(n for n in interacting if n not in balancing)
        self.contacts = tuple(contacts)
        self.potential = potential
        self.k_b = k_b
        self.switch = None
        log.info(
            "Contact configuration %s (%d GIWC faces), interaction %s",
            self.balancing,
            potential.giwc.A.shape[0],
            self.interacting,
        )

    def start_switch(
        self,
        target: Sequence[str],
        target_potential: BalancePotential,
        target_contacts: Sequence[Contact],
        dt: float,
    ) -> ContactSwitch:
        """Begin Algorithm 1 from the current balancing set to ``target``.

        Raises CommandError (and changes nothing) if a switch is running or the
        target configuration has no feasible CoM under the current interaction.
        """
        if self.switch is not None:
            raise CommandError(
                f"A switch to {list(self.switch.target)} is in progress "
                f"(phase {self.switch.phase})"
            )
        target = tuple(target)
        if set(target) == set(self.balancing):
            raise CommandError(f"Already balancing on {list(self.balancing)}")
        assert self.potential is not None
        # The interaction wrenches that remain once joining end-effectors balance:
        # their compliance wrenches leave w_int (they become part of w_bal).
        w_int = self.potential.interaction_wrench_at_origin
        for j, name in enumerate(self.interacting):
            if name in target:
                f = self._f_int[j]
                p = self.dyn.frame_position(name)
                w_int[:3] -= f[:3]
                w_int[3:] -= f[3:] + cross3(p, f[:3])
        self.potential.update_interaction_wrench_at_origin(w_int)
        com_xy = self.dyn.com[:2].copy()
        source_opt = self.potential.argmin(com_xy)
        target_potential.update_interaction_wrench_at_origin(w_int)
        target_opt = target_potential.argmin(com_xy)
        if not target_opt.feasible or target_opt.com_xy is None:
            raise CommandError(
                f"No CoM position balances the robot on {list(target)} under the "
                "current interaction forces"
            )
        if not source_opt.feasible or source_opt.com_xy is None:
            raise CommandError("The current configuration has no feasible CoM")
        union = tuple(dict.fromkeys((*self.balancing, *target)))
        union_contacts = {c.name: c for c in (*self.contacts, *target_contacts)}
        switch = ContactSwitch(
            source=self.balancing,
            target=target,
            w_opt_source=self.potential.balancing_wrench(source_opt.com_xy),
            w_opt_target=target_potential.balancing_wrench(target_opt.com_xy),
            com_opt_source=source_opt.com_xy,
            com_opt_target=target_opt.com_xy,
            weight=self.mass * GRAVITY,
            dt=dt,
        )
        self.qp.set_contacts([_qp_constraint(union_contacts[n]) for n in union])
        self._switch_joining = np.array([n not in self.balancing for n in union])
        self.qp.set_shares(
            np.array([switch.contact_shares()[n] for n in union]), self._switch_joining
        )
        self._switch_target = (list(target_contacts), target_potential)
        self._switch_union = union
        # a joining end-effector stops being an interaction compliance: it balances
        self.interacting = tuple(n for n in self.interacting if n not in union)
        self.switch = switch
        log.info("Contact switch %s -> %s started", list(self.balancing), list(target))
        return switch

    def _finish_switch(self) -> None:
        switch = self.switch
        assert switch is not None
        freed = [n for n in switch.source if n not in switch.target]
        for name in freed:  # a freed end-effector holds where it is, then can move
            self.ee[name].target_position = self.dyn.frame_position(name).copy()
            self.ee[name].target_rotation = self.dyn.frame_rotation(name).copy()
        interacting = [n for n in (*self.interacting, *freed) if n not in switch.target]
        self.set_contact_configuration(switch.target, interacting, self._switch_target)
        self.last_switch = switch
        log.info("Contact switch to %s done", list(switch.target))

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise CommandError(
                f"Unknown controller mode '{mode}'; valid: {', '.join(MODES)}"
            )
        self.mode = mode  # type: ignore[assignment]

    def set_gains(self, changes: dict[str, float]) -> None:
        gains = self.gains.updated(changes)
        if "com_stiffness_xy" in changes and self.potential is not None:
            self.k_b = _gradient_gain(self.potential, gains.com_stiffness_xy)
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
        if g is not self._gains_of_derived:
            self._derive_gains(g)
        dyn = self.dyn
        dyn.update(q, v)
        com = dyn.com
        com_vel = dyn.com_velocity
        cx, cy, cz = com.tolist()
        vx, vy, vz = com_vel.tolist()
        rot_hip = dyn.base_rotation()
        t1 = time.perf_counter()

        # 2. interaction compliances: F_cmd = K (x_d − x) − D ẋ, and F_int = −F_cmd
        # on the robot (rows of f_int), summed at the CoM in world axes (sf, sm)
        k = len(self.interacting)
        f_int = self._f_int[:k]
        sfx = sfy = sfz = smx = smy = smz = 0.0
        if k:
            position = self._int_position[:k]
            error = self._int_error[:k]
            for j, name in enumerate(self.interacting):
                ee = self.ee[name]
                pose = dyn.frame_pose(name)
                position[j] = pose[:3, 3]
                error[j, :3] = ee.target_position
                error[j, 3:] = pin.log3(ee.target_rotation @ pose[:3, :3].T)
            np.multiply(dyn.twists[self._int_rows], self._int_damping[:k], out=f_int)
            error[:, :3] -= position
            error *= self._int_stiffness[:k]
            f_int -= error
            for (px, py, pz), (fx, fy, fz, mx, my, mz) in zip(
                position.tolist(), f_int.tolist(), strict=True
            ):
                rx, ry, rz = px - cx, py - cy, pz - cz
                sfx += fx
                sfy += fy
                sfz += fz
                smx += mx + ry * fz - rz * fy
                smy += my + rz * fx - rx * fz
                smz += mz + rx * fy - ry * fx
        # the same total at the world origin, for the potential (eq. 9, 12)
        w_int_at_origin = self._w_int_at_origin
        w_int_at_origin[:] = (
            sfx,
            sfy,
            sfz,
            smx + cy * sfz - cz * sfy,
            smy + cz * sfx - cx * sfz,
            smz + cx * sfy - cy * sfx,
        )

        # 3. CoM wrench F_c (world axes, at the CoM)
        pot = self.potential
        assert pot is not None
        pot.update_interaction_wrench_at_origin(w_int_at_origin)
        h, grad, feasible = pot.evaluate(com[:2])
        switch = self.switch
        if switch is not None:  # Algorithm 1, eq. (17)-(18)
            fcx, fcy = switch.com_force(
                pot.balancing_wrench(com[:2]),
                com_vel[:2],
                g.com_stiffness_xy,
                g.com_damping_xy,
            ).tolist()
            shares = switch.contact_shares()
            self.qp.set_shares(
                np.array([shares[n] for n in self._switch_union]), self._switch_joining
            )
        elif self.mode == "giwc":
            if feasible:
                self._fallback_target = None
                gx, gy = grad.tolist()
                fcx = -self.k_b * gx - g.com_damping_xy * vx  # eq. (15)
                fcy = -self.k_b * gy - g.com_damping_xy * vy
            else:
                fcx, fcy = self._outside_giwc_force(pot, com, com_vel, grad).tolist()
        else:
            cdx, cdy = self.com_desired[0], self.com_desired[1]
            fcx = g.com_stiffness_xy * (cdx - cx) - g.com_damping_xy * vx
            fcy = g.com_stiffness_xy * (cdy - cy) - g.com_damping_xy * vy
        norm = math.hypot(fcx, fcy)
        if norm > g.max_com_force_xy:
            scale = g.max_com_force_xy / norm
            fcx *= scale
            fcy *= scale
        fcz = g.com_stiffness_z * (self.com_desired[2] - cz) - g.com_damping_z * vz
        ex, ey, ez = pin.log3(self.rot_desired @ rot_hip.T).tolist()
        wx, wy, wz = (rot_hip @ v[3:6]).tolist()  # hip angular velocity, world axes
        ko, do = g.orientation_stiffness, g.orientation_damping
        f_c = (fcx, fcy, fcz, ko * ex - do * wx, ko * ey - do * wy, ko * ez - do * wz)
        self._f_c[:] = f_c
        t2 = time.perf_counter()

        # 4. QP (eq. 4–6): Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int
        w_des = self._w_des
        w_des[:] = (
            fcx - sfx,
            fcy - sfy,
            fcz - sfz + self.mass * GRAVITY,
            f_c[3] - smx,
            f_c[4] - smy,
            f_c[5] - smz,
        )
        result = self.qp.solve(com, w_des)
        if switch is not None:
            switch.leaving_load = sum(
                float(result.forces[i, 2])
                for i, name in enumerate(self._switch_union)
                if name not in switch.target
            )
        t3 = time.perf_counter()

        # 5. torques, eq. (7), + null-space posture + joint damping:
        # τ = −J̄ᵀ F + N τ0 − D_j q̇ with N = I − J̄ᵀ P, P = (J̄ J̄ᵀ + λI)⁻¹ J̄, so
        # τ = τ0 − J̄ᵀ (F + P τ0) − D_j q̇, F the stacked wrenches on the robot
        # (F_bal, F_int)
        qp_contacts = self._switch_union if switch is not None else self.balancing
        key = (qp_contacts, self._interacting)
        rows_index, balancing_slots, interaction_slots = self._layout(key)
        if rows_index is None:  # every end-effector takes part: J̄ as stacked
            jstack = dyn.jbar_stacked
        else:
            jstack = self._jstack[: len(rows_index)]
            np.take(dyn.jbar_stacked, rows_index, axis=0, out=jstack)
        rows = jstack.shape[0]
        wrenches = self._wrenches[:rows]
        wrenches[balancing_slots] = result.forces.ravel()
        wrenches[interaction_slots] = f_int.ravel()
        # τ0 = K_p (q_ref − q) − D_p q̇, the posture task
        tau_posture = self._tau_posture
        np.subtract(self.q_ref, q[7:], out=tau_posture)
        tau_posture *= g.posture_stiffness
        joint_velocity = v[6:]
        np.multiply(joint_velocity, g.posture_damping, out=self._scratch_n)
        tau_posture -= self._scratch_n
        # P changes with the posture only; refreshed every few ticks.
        if (
            self._ticks_since_projector >= PROJECTOR_PERIOD
            or key != self._projector_key
        ):
            jjt = jstack @ jstack.T
            jjt.flat[:: rows + 1] += 1e-6
            self._projector = np.linalg.solve(jjt, jstack)
            self._projector_key = key
            self._ticks_since_projector = 0
        self._ticks_since_projector += 1
        y = self._projector @ tau_posture
        y += wrenches
        tau = self.tau
        np.dot(jstack.T, y, out=tau)
        np.subtract(tau_posture, tau, out=tau)
        np.multiply(joint_velocity, g.joint_damping, out=self._scratch_n)
        tau -= self._scratch_n
        np.minimum(tau, self.effort_limits, out=tau)
        np.maximum(tau, self._neg_limits, out=tau)
        t4 = time.perf_counter()

        self._last = (result, h, feasible, w_des, (t0, t1, t2, t3, t4))
        self._last_contacts = qp_contacts
        self._info = None
        if switch is not None and switch.phase == "done":
            self._finish_switch()
        return self.tau

    def _derive_gains(self, g: BalanceGains) -> None:
        """Per-component gain vectors of the interaction compliances, cached."""
        self._int_damping[:, :3] = g.hand_damping
        self._int_damping[:, 3:] = g.hand_rot_damping
        self._int_stiffness[:, :3] = g.hand_stiffness
        self._int_stiffness[:, 3:] = g.hand_rot_stiffness
        self._gains_of_derived = g

    def _layout(
        self, key: tuple[tuple[str, ...], tuple[str, ...]]
    ) -> tuple[IntArray | None, IntArray, IntArray]:
        """Rows of J̄ for (balancing contacts, interaction end-effectors) and where
        their wrenches go in the stacked wrench vector; cached per configuration.

        Rows keep the dynamics' end-effector order (the null-space projector does
        not depend on the row order); ``None`` when that is every row, as stacked.
        """
        layout = self._layouts.get(key)
        if layout is None:
            qp_contacts, interacting = key
            index = self.dyn.index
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

    def _candidate_values(self, com_xy: FloatArray) -> dict[str, float]:
        """H of every candidate configuration at the current CoM (Fig. 8)."""
        if self.potential is None:
            return {}
        w_int = self.potential.interaction_wrench_at_origin
        out = {}
        for names, cand in self.candidates.items():
            cand.update_interaction_wrench_at_origin(w_int)
            out["+".join(names)] = cand.evaluate(com_xy).value
        return out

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
                n: result.forces[k].tolist() for k, n in enumerate(self._last_contacts)
            },
            "switch": self.switch.as_json() if self.switch is not None else None,
            "candidate_potentials": self._candidate_values(com_xy),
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


def frame_from_normal(normal: FloatArray, reference: FloatArray) -> FloatArray:
    """A contact frame whose z is the surface normal (into the robot) and whose x is
    the reference frame's x projected on the surface."""
    z = normal / np.linalg.norm(normal)
    x = reference[:, 0] - (reference[:, 0] @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = reference[:, 1] - (reference[:, 1] @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, cross3(z, x), z])


def _yaw_matrix(yaw: float) -> FloatArray:
    c, s_ = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])


def _clean_rotation(rotation: FloatArray) -> FloatArray:
    """Zero the round-off left in an almost axis-aligned rotation, re-orthonormalize."""
    r = np.where(np.abs(rotation) < 1e-9, 0.0, rotation)
    u, _, vt = np.linalg.svd(r)
    return u @ vt


SAME_YAW = np.radians(1.0)
"""Feet whose yaws differ by less than this get the mean yaw [rad]."""
SAME_HEIGHT = 0.002
"""Feet whose heights differ by less than this get the mean height [m]."""


def regularized_ground_poses(
    poses: dict[str, tuple[FloatArray, FloatArray]],
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Contact frames of soles on the floor, free of near-degeneracies.

    Each sole frame takes the floor's normal (:func:`surface_aligned`). Feet whose
    yaws differ by under 1° take their mean yaw, and heights within 2 mm their mean:
    a 0.04° relative yaw splits every GIWC face into near-duplicates that bias
    H = Σ 1/d_i (DESIGN.md) and defeat floating-point cdd, for a modelling change
    far below what the sole's friction pyramid resolves.
    """
    out = {n: (p.copy(), surface_aligned(r)) for n, (p, r) in poses.items()}
    flat = [n for n, (_, r) in out.items() if abs(r[2, 2] - 1.0) < 1e-12]
    if len(flat) < 2:
        return out
    yaws = np.array([math.atan2(out[n][1][1, 0], out[n][1][0, 0]) for n in flat])
    mean_yaw = math.atan2(np.sin(yaws).mean(), np.cos(yaws).mean())
    if np.abs(np.angle(np.exp(1j * (yaws - mean_yaw)))).max() < SAME_YAW:
        c, s_ = math.cos(mean_yaw), math.sin(mean_yaw)
        rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        for n in flat:
            out[n] = (out[n][0], rot.copy())
    heights = np.array([out[n][0][2] for n in flat])
    if heights.max() - heights.min() < SAME_HEIGHT:
        for n in flat:
            out[n][0][2] = heights.mean()
    return out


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
