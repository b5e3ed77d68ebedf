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
4. Wrench-distribution QP, eq. (4)–(6) (server/control/wrench_qp.py), for the balancing
   wrenches F_bal, with Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int (all wrenches
   ON the robot, g0 = (0, 0, −g) the robot model's gravity).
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
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.control.com_law import (
    giwc_force_xy,
    gradient_gain,
    outside_giwc_target,
    saturate_xy,
    spring_force_xy,
    upright_wrench,
)
from server.control.config import MODES, BalanceGains, EndEffector, Mode
from server.control.contact_switching import ContactSwitch
from server.control.interaction_compliance import InteractionCompliances
from server.control.stance import contact_models, stance_potential
from server.control.torque_mapping import TorqueMapping
from server.control.wrench_qp import ContactConstraint, WrenchDistributionQP
from server.core.errors import ControlError
from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact
from server.stability.wrenches import move_moment_point

log = logging.getLogger(__name__)


class BalanceController:
    """Computes joint torques with the paper's controller.

    :meth:`compute` re-raises any failure of a tick after marking it in the
    diagnostics; the configuration methods raise :class:`ControlError` and change
    nothing.
    """

    def __init__(
        self,
        dynamics: RobotDynamics,
        joint_names: tuple[str, ...],
        end_effectors: Sequence[EndEffector],
        effort_limits: FloatArray,
        mode: Mode = "giwc",
        gains: BalanceGains | None = None,
    ) -> None:
        self.dyn = dynamics
        self.joint_names = joint_names
        self.ee = {e.name: e for e in end_effectors}
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self.mode: Mode = mode
        self.gains = gains if gains is not None else BalanceGains()
        self.mass = dynamics.mass
        self.gravity = dynamics.gravity_acceleration
        """g [m/s²] of the robot model: gravity is (0, 0, −g)."""
        self.weight = self.mass * self.gravity
        """m g [N]."""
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
        self.torque_map = TorqueMapping(self.effort_limits, len(self.ee), self.n)
        self.tau = self.torque_map.tau
        """Joint torques (n,) [N·m] of the last tick (the torque map's array)."""
        self._info: dict[str, Any] | None = {"mode": mode}
        self._last: tuple | None = None
        n_ee = len(self.ee)
        # per-tick buffers (written in place)
        self.compliances = InteractionCompliances(n_ee)
        self._f_c = np.zeros(6)
        self._w_des = np.zeros(6)
        self._int_rows: tuple[int, ...] = ()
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
        self._fallback_target: FloatArray | None = None

    # --- configuration (called from the simulation thread) ---------------------
    @property
    def interacting(self) -> tuple[str, ...]:
        """End-effectors under an interaction compliance (not balancing)."""
        return self._interacting

    @interacting.setter
    def interacting(self, names: Sequence[str]) -> None:
        self._interacting = tuple(names)
        self._int_rows = tuple(self.dyn.index[n] for n in self._interacting)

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
        return contact_models(names, self.dyn, self.ee, self.surface_normals)

    def potential_of(self, contacts: Sequence[Contact]) -> BalancePotential:
        """H (eq. 13) on the GIWC (eq. 8) of these contacts, in the stance's heading."""
        feet = [n for n, e in self.ee.items() if e.kind == "foot"]
        return stance_potential(contacts, feet, self.mass, self.gravity)

    def set_contact_configuration(
        self,
        balancing: Sequence[str],
        interacting: Sequence[str],
        prepared: tuple[list[Contact], BalancePotential] | None = None,
    ) -> None:
        """New balancing set: contacts at the current frame poses, GIWC, QP setup."""
        unknown = sorted((set(balancing) | set(interacting)) - set(self.ee))
        if unknown:
            raise ControlError(
                f"Unknown end-effector(s) {unknown}; valid: {', '.join(self.ee)}"
            )
        if not balancing:
            raise ControlError("At least one balancing end-effector is needed")
        if prepared is None:
            contacts = self.make_contacts(balancing)
            potential = self.potential_of(contacts)
        else:
            contacts, potential = prepared
        k_b = gradient_gain(potential, self.gains.com_stiffness_xy)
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

        Raises ControlError (and changes nothing) if a switch is running or the
        target configuration has no feasible CoM under the current interaction.
        """
        if self.switch is not None:
            raise ControlError(
                f"A switch to {list(self.switch.target)} is in progress "
                f"(phase {self.switch.phase})"
            )
        target = tuple(target)
        if set(target) == set(self.balancing):
            raise ControlError(f"Already balancing on {list(self.balancing)}")
        assert self.potential is not None
        # The interaction wrenches that remain once joining end-effectors balance:
        # their compliance wrenches leave w_int (they become part of w_bal).
        w_int = self.potential.interaction_wrench_at_origin
        origin = np.zeros(3)
        for j, name in enumerate(self.interacting):
            if name in target:
                f = self.compliances.wrenches[j]
                w_int -= move_moment_point(f, self.dyn.frame_position(name), origin)
        self.potential.update_interaction_wrench_at_origin(w_int)
        com_xy = self.dyn.com[:2].copy()
        source_opt = self.potential.argmin(com_xy)
        target_potential.update_interaction_wrench_at_origin(w_int)
        target_opt = target_potential.argmin(com_xy)
        if not target_opt.feasible or target_opt.com_xy is None:
            raise ControlError(
                f"No CoM position balances the robot on {list(target)} under the "
                "current interaction forces"
            )
        if not source_opt.feasible or source_opt.com_xy is None:
            raise ControlError("The current configuration has no feasible CoM")
        union = tuple(dict.fromkeys((*self.balancing, *target)))
        union_contacts = {c.name: c for c in (*self.contacts, *target_contacts)}
        switch = ContactSwitch(
            source=self.balancing,
            target=target,
            w_opt_source=self.potential.balancing_wrench(source_opt.com_xy),
            w_opt_target=target_potential.balancing_wrench(target_opt.com_xy),
            com_opt_source=source_opt.com_xy,
            com_opt_target=target_opt.com_xy,
            weight=self.weight,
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
            raise ControlError(
                f"Unknown controller mode '{mode}'; valid: {', '.join(MODES)}"
            )
        self.mode = mode  # type: ignore[assignment]

    def set_gains(self, changes: dict[str, float]) -> None:
        gains = self.gains.updated(changes)
        if "com_stiffness_xy" in changes and self.potential is not None:
            self.k_b = gradient_gain(self.potential, gains.com_stiffness_xy)
        self.gains = gains

    # --- the tick ---------------------------------------------------------------
    def compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """Joint torques (n,) [N·m], Pinocchio joint order.

        A failure is marked in :meth:`info` (``qp_status`` ``error``) and raised:
        the simulation's fault handling (server/sim/faults.py, ``_control``)
        applies safe torques, rate-limits the log and reports status ``fault``.
        """
        try:
            return self._compute(q, v)
        except Exception:
            self._last = None
            self._info = {"mode": self.mode, "qp_status": "error"}
            raise

    def _compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        t0 = time.perf_counter()
        g = self.gains
        dyn = self.dyn
        dyn.update(q, v)
        com = dyn.com
        com_vel = dyn.com_velocity
        cx, cy, cz = com.tolist()
        vx, vy, vz = com_vel.tolist()
        rot_hip = dyn.base_rotation()
        t1 = time.perf_counter()

        # 2. interaction compliances: F_int (on the robot), total at the CoM
        k = len(self._interacting)
        sfx, sfy, sfz, smx, smy, smz = self.compliances.compute(
            dyn, self.ee, self._interacting, self._int_rows, g, (cx, cy, cz)
        )
        f_int = self.compliances.wrenches[:k]

        # 3. CoM wrench F_c (world axes, at the CoM)
        pot = self.potential
        assert pot is not None
        # the interaction total at the world origin, for the potential (eq. 9, 12):
        # move_moment_point written out in floats (0.3 µs; the call costs 2 µs)
        pot.update_interaction_wrench_at_origin(
            (
                sfx,
                sfy,
                sfz,
                smx + cy * sfz - cz * sfy,
                smy + cz * sfx - cx * sfz,
                smz + cx * sfy - cy * sfx,
            )
        )
        h, grad, feasible = pot.evaluate((cx, cy))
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
                fcx, fcy = giwc_force_xy(grad, vx, vy, self.k_b, g.com_damping_xy)
            else:  # outside the GIWC: a spring to a target kept until back inside
                if self._fallback_target is None:
                    self._fallback_target = outside_giwc_target(pot, com[:2], grad)
                fcx, fcy = spring_force_xy(
                    self._fallback_target,
                    *(cx, cy, vx, vy),
                    g.com_stiffness_xy,
                    g.com_damping_xy,
                )
        else:
            fcx, fcy = spring_force_xy(
                self.com_desired, cx, cy, vx, vy, g.com_stiffness_xy, g.com_damping_xy
            )
        fcx, fcy = saturate_xy(fcx, fcy, g.max_com_force_xy)
        fcz, mcx, mcy, mcz = upright_wrench(
            g, self.com_desired[2], cz, vz, self.rot_desired, rot_hip, v[3:6]
        )
        f_c = (fcx, fcy, fcz, mcx, mcy, mcz)
        self._f_c[:] = f_c
        t2 = time.perf_counter()

        # 4. QP (eq. 4–6): Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int
        w_des = self._w_des
        w_des[:] = (
            fcx - sfx,
            fcy - sfy,
            fcz - sfz + self.weight,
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

        # 5. torques, eq. (7), + null-space posture + joint damping
        qp_contacts = self._switch_union if switch is not None else self.balancing
        self.torque_map.compute(
            dyn,
            (qp_contacts, self._interacting),
            result.forces,
            f_int,
            self.q_ref,
            q[7:],
            v[6:],
            g,
        )
        t4 = time.perf_counter()

        self._last = (result, h, feasible, w_des, (t0, t1, t2, t3, t4))
        self._last_contacts = qp_contacts
        self._info = None
        if switch is not None and switch.phase == "done":
            self._finish_switch()
        return self.tau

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
                n: self.compliances.wrenches[j].tolist()
                for j, n in enumerate(self.interacting)
            },
        }
        return self._info


def _qp_constraint(contact: Contact) -> ContactConstraint:
    a_world, b = contact.hrep_world_axes
    return ContactConstraint(contact.name, contact.position.copy(), a_world, b)
