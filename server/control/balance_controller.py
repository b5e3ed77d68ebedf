"""The paper's balancing controller (§II-B, §III-B) on top of Henze et al. IJRR 2016.

Each tick, from the measured state (ideal estimation: the simulator's base pose,
twist and joint states):

1. Pinocchio dynamics; CoM frame C at the CoM with the hip's orientation (§II-A).
2. Cartesian compliances on the interaction end-effectors give their commanded
   wrenches F_cmd = K (x_d − x) − D ẋ. The robot expects the environment to answer
   with the opposite wrench, so the interaction wrench ON the robot used in eq. (5)
   and (9) is F_int = −F_cmd — commanded, not measured, as in the paper.
3. The CoM wrench F_c: x/y part by eq. (15), F_c,b = −k_b ∇H − D ẋ_c (``giwc``),
   or by a spring to a fixed CoM (``com_compliance``, ref. [5]), or by eq. (18)
   while contacts switch; z and orientation by impedances.
4. Wrench-distribution QP, eq. (4)–(6) (server/control/wrench_qp.py), for the
   balancing wrenches F_bal, with Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int (all
   wrenches ON the robot, g0 = (0, 0, −g) the robot model's gravity).
5. Torques by eq. (7), τ = −J̄_balᵀ F_bal − J̄_intᵀ F_int, with J̄ the joint part of
   the end-effector Jacobians in CoM coordinates (v_c, q̇): J̄ = J_q − [J_com,q; 0]
   (the end-effector moves with the CoM frame when only the CoM frame moves). A
   null-space posture task and joint damping are added (ref. [5]), and τ is clamped
   to the effort limits.

The contact configuration the tick works on (balancing set, GIWC potential, QP,
switches) is :class:`~server.control.contact_configuration.ContactConfiguration`,
the base class. What a tick reports is :class:`ControllerDiagnostics`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.control.com_law import (
    giwc_force_xy,
    outside_giwc_target,
    saturate_xy,
    spring_force_xy,
    upright_wrench,
)
from server.control.config import MODES as MODES  # until view and API use config
from server.control.config import BalanceGains, EndEffector, Mode
from server.control.contact_configuration import (
    ACTUATION_REFRESH_PERIOD,
    ContactConfiguration,
)
from server.control.diagnostics import ControllerDiagnostics
from server.control.torque_mapping import TorqueMapping
from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics
from server.stability.balance_potential import BalancePotential

Floats6 = tuple[float, float, float, float, float, float]


class BalanceController(ContactConfiguration):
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
        super().__init__(dynamics, end_effectors, mode, gains)
        self.joint_names = joint_names
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self.n = len(joint_names)
        self.q_ref = np.zeros(self.n)
        """Posture the null-space task holds (n,) [rad]."""
        self.com_desired = np.zeros(3)
        """CoM of ``com_compliance`` and the height the z impedance holds [m]."""
        self.rot_desired = np.eye(3)
        """Hip orientation the orientation impedance holds."""
        self.torque_map = TorqueMapping(self.effort_limits, len(self.ee), self.n)
        self.tau = self.torque_map.tau
        """Joint torques (n,) [N·m] of the last tick (the torque map's array)."""
        self._diagnostics: ControllerDiagnostics | None = ControllerDiagnostics(mode)
        """The last tick's diagnostics, built on demand (None: not built yet)."""
        self._info: dict[str, Any] | None = None
        """Their JSON form, built on demand."""
        self._last: tuple | None = None
        """(QP result, H, feasible, the five time stamps) of the last tick."""
        self._last_contacts: tuple[str, ...] = ()
        """The QP's contacts in the last tick."""
        # per-tick buffers (written in place)
        self._f_c = np.zeros(6)
        self._w_des = np.zeros(6)
        self._fallback_target: FloatArray | None = None
        """Outside the GIWC: where the CoM is pulled, kept until it is back inside."""
        self.limb_joints = limb_joints(dynamics, tuple(self.ee))
        """End-effector -> indices (into τ) of the joints of its own limb."""
        self._at_limit = self.effort_limits * (1.0 - 1e-9)
        self._abs_tau = np.zeros(self.n)
        self._over = np.zeros(self.n, dtype=bool)
        """Joints at their effort limits in the last tick (buffers, as |τ|)."""
        self._ticks = 0

    def reset(
        self, q: FloatArray, balancing: Sequence[str], interacting: Sequence[str]
    ) -> None:
        """Hold the pose q (nq,): posture, CoM, hip orientation, end-effector poses."""
        self.dyn.update(q, np.zeros(self.dyn.nv))
        self.q_ref[:] = q[7:]
        self.com_desired[:] = self.dyn.com
        self.rot_desired[:] = self.dyn.base_rotation()
        self.compliances.reset()
        for name in self.ee:
            self.ee[name].target_position = self.dyn.frame_position(name).copy()
            self.ee[name].target_rotation = self.dyn.frame_rotation(name).copy()
        self.set_contact_configuration(balancing, interacting)

    # --- the tick ---------------------------------------------------------------
    def compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """Joint torques (n,) [N·m], Pinocchio joint order.

        A failure is marked in :meth:`diagnostics` (``qp_status`` ``error``) and
        raised: the simulation's fault handling (server/sim/faults.py) applies safe
        torques, rate-limits the log and reports status ``fault``.
        """
        try:
            return self._compute(q, v)
        except Exception:
            self._last = None
            self._set_diagnostics(ControllerDiagnostics(self.mode, qp_status="error"))
            raise

    def _compute(self, q: FloatArray, v: FloatArray) -> FloatArray:
        t0 = time.perf_counter()
        dyn = self.dyn
        dyn.update(q, v)
        self._ticks += 1
        if self.actuation_aware and self._ticks % ACTUATION_REFRESH_PERIOD == 0:
            self.refresh_actuation()  # the limbs' sets at this posture
        t1 = time.perf_counter()
        h, feasible, f_c, f_int = self._com_wrench(v)  # steps 2 and 3
        t2 = time.perf_counter()
        # 4. QP (eq. 4–6): Σ Ad_balᵀ F_bal = F_c − m g0 − Σ Ad_intᵀ F_int
        fcx, fcy, fcz, mcx, mcy, mcz = f_c
        sfx, sfy, sfz, smx, smy, smz = f_int
        w_des = self._w_des
        w_des[:] = (
            fcx - sfx,
            fcy - sfy,
            fcz - sfz + self.weight,
            mcx - smx,
            mcy - smy,
            mcz - smz,
        )
        result = self.qp.solve(dyn.com, w_des)
        switch = self.switch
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
            self.compliances.wrenches[: len(self._interacting)],
            self.q_ref,
            q[7:],
            v[6:],
            self.gains,
        )
        max_force = self.gains.arm_yield_force
        if max_force > 0:  # a saturated interaction limb's compliance yields
            over = self._over
            abs_tau = np.abs(self.tau, out=self._abs_tau)
            np.greater_equal(abs_tau, self._at_limit, out=over)
            anywhere = bool(over.any())
            offsets, limbs = self.compliances.offsets, self.limb_joints
            for name in self._interacting:
                # no joint at its limit and no yield under way: nothing to do
                # (one test for all limbs, the usual tick: 5 µs less)
                if not anywhere and name not in offsets:
                    continue
                saturated = anywhere and bool(over[limbs[name]].any())
                self.compliances.yield_step(
                    name,
                    saturated,
                    dyn.frame_position(name),
                    self.ee[name].target_position,
                    max_force,
                )
        t4 = time.perf_counter()
        self._last = (result, h, feasible, (t0, t1, t2, t3, t4))
        self._last_contacts = qp_contacts
        self._diagnostics = None
        self._info = None
        if switch is not None and switch.phase == "done":
            self._finish_switch()
        return self.tau

    def _com_wrench(self, v: FloatArray) -> tuple[float, bool, Floats6, Floats6]:
        """Steps 2 and 3 at the updated dynamics: (H, feasible, F_c, Σ F_int), both
        wrenches in world axes with the moment about the CoM [N, N·m]."""
        g, dyn = self.gains, self.dyn
        cx, cy, cz = dyn.com.tolist()
        vx, vy, vz = dyn.com_velocity.tolist()
        # 2. interaction compliances: F_int (on the robot), total at the CoM
        f_int = self.compliances.compute(
            dyn, self.ee, self._interacting, self._int_rows, g, (cx, cy, cz)
        )
        sfx, sfy, sfz, smx, smy, smz = f_int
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
        if feasible and self.switch is None and self.mode == "giwc":  # eq. (15)
            # inline, the common tick (a method call costs ~0.5 µs of ~40)
            self._fallback_target = None
            fx, fy = giwc_force_xy(grad, vx, vy, self.k_b, g.com_damping_xy)
        else:
            fx, fy = self._other_com_force_xy(pot, grad, feasible, cx, cy, vx, vy)
        fcx, fcy = saturate_xy(fx, fy, g.max_com_force_xy)
        rot_hip = dyn.base_rotation()
        fcz, mcx, mcy, mcz = upright_wrench(
            g, self.com_desired[2], cz, vz, self.rot_desired, rot_hip, v[3:6]
        )
        f_c = (fcx, fcy, fcz, mcx, mcy, mcz)
        self._f_c[:] = f_c
        return h, feasible, f_c, f_int

    def _other_com_force_xy(
        self,
        pot: BalancePotential,
        grad: FloatArray,
        feasible: bool,
        cx: float,
        cy: float,
        vx: float,
        vy: float,
    ) -> tuple[float, float]:
        """Step 3's horizontal CoM force [N] before saturation, at the CoM state
        (x_c, y_c, ẋ_c, ẏ_c), in the other cases: Algorithm 1 while switching
        (eq. 17–18, and the QP shares), the ``com_compliance`` spring, or outside
        the GIWC a spring to a target."""
        g = self.gains
        switch = self.switch
        if switch is not None:
            fcx, fcy = switch.com_force(
                pot.balancing_wrench(self.dyn.com[:2]),
                self.dyn.com_velocity[:2],
                g.com_stiffness_xy,
                g.com_damping_xy,
            ).tolist()
            shares = switch.contact_shares()
            self.qp.set_shares(
                np.array([shares[n] for n in self._switch_union]), self._switch_joining
            )
            return fcx, fcy
        if self.mode != "giwc":
            return spring_force_xy(
                self.com_desired, cx, cy, vx, vy, g.com_stiffness_xy, g.com_damping_xy
            )
        # giwc mode, outside the GIWC: a spring to a target kept until back inside
        if self._fallback_target is None:
            self._fallback_target = outside_giwc_target(pot, self.dyn.com[:2], grad)
        return spring_force_xy(
            self._fallback_target, cx, cy, vx, vy, g.com_stiffness_xy, g.com_damping_xy
        )

    # --- what the tick reports ------------------------------------------------
    @property
    def com_wrench(self) -> FloatArray:
        """F_c (6,) of the last tick: world axes, moment about the CoM [N, N·m]
        (a read-only view)."""
        return _read_only(self._f_c)

    @property
    def desired_contact_wrench(self) -> FloatArray:
        """w_des (6,) of the last tick, the right-hand side of eq. (5): what the
        balancing contacts must exert at the CoM [N, N·m] (a read-only view)."""
        return _read_only(self._w_des)

    @property
    def last_qp_status(self) -> str | None:
        """The wrench QP's status in the last tick (``ok``, ``relaxed``…), or None
        before the first tick or after one that failed."""
        return self._last[0].status if self._last is not None else None

    def last_contact_wrenches(self) -> dict[str, FloatArray]:
        """The QP's wrench of each contact in the last tick, at its contact point
        (world axes, on the robot) [N, N·m]."""
        if self._last is None:
            return {}
        forces = self._last[0].forces
        return {n: forces[k] for k, n in enumerate(self._last_contacts)}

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

    def limb_torque_ratios(self, names: Sequence[str]) -> dict[str, float]:
        """max_j |τ_j| / τ_max,j over each end-effector's own limb, last tick."""
        tau, limits = self.tau, self.effort_limits
        out = {}
        for name in names:
            idx = self.limb_joints[name]
            out[name] = float((np.abs(tau[idx]) / limits[idx]).max())
        return out

    def diagnostics(self) -> ControllerDiagnostics:
        """Mode and values of the last tick, built on the first request after it."""
        if self._diagnostics is not None:
            return self._diagnostics
        if self._last is None:
            return ControllerDiagnostics(self.mode)
        result, h, feasible, (t0, t1, t2, t3, t4) = self._last
        pot = self.potential
        com_xy = self.dyn.com[:2]
        forces = result.forces.tolist()
        wrenches = self.compliances.wrenches
        law = self.compliances.law_wrenches
        return self._set_diagnostics(
            ControllerDiagnostics(
                mode=self.mode,
                balancing=tuple(self.balancing),
                interacting=tuple(self.interacting),
                potential=float(h),
                margin=pot.margin(com_xy) if pot is not None else None,
                feasible=bool(feasible),
                qp_status=result.status,
                slack_norm=result.slack_norm,
                qp_iterations=result.iterations,
                tick_us=(t4 - t0) * 1e6,
                dynamics_us=(t1 - t0) * 1e6,
                potential_us=(t2 - t1) * 1e6,
                qp_us=(t3 - t2) * 1e6,
                torques_us=(t4 - t3) * 1e6,
                com_force=tuple(self._f_c.tolist()),  # type: ignore[arg-type]
                com_desired=tuple(self.com_desired.tolist())  # type: ignore[arg-type]
                if self.mode == "com_compliance"
                else None,
                k_b=self.k_b,
                contact_wrenches={
                    n: tuple(forces[k]) for k, n in enumerate(self._last_contacts)
                },
                switch=self.switch.diagnostics() if self.switch is not None else None,
                candidate_potentials=self._candidate_values(com_xy),
                interaction_wrenches={
                    n: tuple(wrenches[j].tolist())
                    for j, n in enumerate(self.interacting)
                },
                law_interaction_wrenches={
                    n: tuple(law[j].tolist()) for j, n in enumerate(self.interacting)
                },
                actuation_aware=self.actuation_aware,
                normal_force_caps=self.normal_force_caps(),
                limb_torque_ratios=self.limb_torque_ratios(self._last_contacts),
            )
        )

    def _set_diagnostics(
        self, diagnostics: ControllerDiagnostics
    ) -> ControllerDiagnostics:
        self._diagnostics = diagnostics
        self._info = None
        return diagnostics

    def info(self) -> dict[str, Any]:
        """:meth:`diagnostics` as the JSON-ready dict the snapshot carries (kept
        until its readers use :class:`ControllerDiagnostics`; cached per tick)."""
        if self._info is None:
            self._info = self.diagnostics().as_json()
        return self._info


def limb_joints(dyn: RobotDynamics, names: Sequence[str]) -> dict[str, np.ndarray]:
    """For each end-effector frame, the indices (into τ, Pinocchio joint order)
    of the joints on its path from the base that no other end-effector's path
    shares: a hand's arm (not the torso), a foot's leg."""
    model = dyn.model
    paths = {}
    for name in names:
        joint = model.frames[model.getFrameId(name)].parentJoint
        paths[name] = {j for j in model.supports[joint] if model.joints[j].nv == 1}
    out = {}
    for name, path in paths.items():
        shared = set().union(*(p for n, p in paths.items() if n != name))
        out[name] = np.array(
            sorted(model.joints[j].idx_v - 6 for j in path - shared), dtype=np.intp
        )
    return out


def _read_only(array: FloatArray) -> FloatArray:
    view = array.view()
    view.flags.writeable = False
    return view
