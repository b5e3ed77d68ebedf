"""What is about to give way: joints at their torque limits, a relaxed wrench QP,
feet that slid or turned under the controller, forces the controller does not know.

The controller balances on what it *commands*: the interaction force it expects
is its own compliance's command (F_int = −F_cmd), its contacts are where the feet
were put down. When a joint saturates, the arm no longer exerts what was
commanded; when a foot creeps, the real sole no longer matches the contact model.
The margin it computes then stays green while the robot goes down. This module
compares what the controller believes with what the simulation measures, every
:data:`CHECK_PERIOD` ticks, and says so in words a student understands
(:class:`Alert`), before the fall:

* the margin of the **measured** contact wrench: the feet's F/T wrenches (and the
  commanded wrench of a balancing hand, which has no sensor) against the stance's
  GIWC, beside the controller's own margin;
* the force the controller does not know: measured minus commanded foot forces;
* which joints sit at their effort limits, and since when;
* how long the QP has been relaxed (the balancing wrench outside what the
  contacts can carry);
* how far each balancing foot slid or turned since its contact was made;
* how far a saturated interaction limb's compliance has yielded (the spring let
  the hand go rather than drag the robot after it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from server.core.types import FloatArray
from server.sim.values import HEALTHY, Alert, BalanceHealth
from server.stability.contact_model import Contact
from server.stability.wrenches import move_moment_point

if TYPE_CHECKING:
    from server.sim.loop import Simulation

CHECK_PERIOD = 50
"""Ticks between checks (50 ms at 1 kHz: 20 Hz, faster than the status is read;
each check costs ≈ 150 µs warm and ≈ 270 µs at real time, so at 10 ms it took 3 %
of a lab's core, at 20 ms still 5 % of the loop in a py-spy profile). The notices'
times (0.2–0.5 s) are well above it."""
SATURATION_RATIO = 0.995
"""A joint is at its limit when |τ| ≥ this share of its effort limit."""
SATURATION_NOTICE = 0.5
"""A joint at its limit for longer than this [s] is reported."""
RELAXED_NOTICE = 0.2
"""A QP relaxed for longer than this [s] is reported."""
UNKNOWN_FORCE_NOTICE = 25.0
"""Measured and commanded foot forces differing by more than this [N] for longer
than UNKNOWN_FORCE_TIME are reported (a short impact is not)."""
UNKNOWN_FORCE_TIME = 0.5
LAG_NOTICE = 0.05
"""An interaction end-effector this far from its target [m] is reported."""
YIELD_NOTICE = 0.03
"""A compliance target that has yielded this far [m] is reported."""
SLIP_NOTICE = 0.005
"""A balancing foot that slid more than this [m] since it was placed…"""
TURN_NOTICE_DEG = 2.0
"""…or turned more than this [deg] is reported."""


class BalanceWatch:
    """Follows the loop; :meth:`check` every CHECK_PERIOD ticks."""

    def __init__(self, joint_names: Sequence[str], effort_limits: FloatArray) -> None:
        self.joint_names = tuple(joint_names)
        self._limits = np.asarray(effort_limits, dtype=float) * SATURATION_RATIO
        self._watched = np.array(
            [not any(w in n for w in UNWATCHED) for n in self.joint_names]
        )
        """Joints whose saturation matters for balance (not the grippers, which
        hold their fingers closed at the limit by design)."""
        self.reset()

    def reset(self) -> None:
        self._sat_since = np.full(len(self.joint_names), np.nan)
        self._relaxed_since: float | None = None
        self._unknown_since: float | None = None
        self._placed: dict[str, tuple[FloatArray, FloatArray]] = {}
        self._placed_key: tuple = ()
        self._placed_time = 0.0
        self.health = HEALTHY

    def check(
        self,
        now: float,
        tau: FloatArray,
        qp_status: str | None,
        margin_commanded: float | None,
        contacts: Sequence[Contact],
        giwc: object,
        commanded: dict[str, Sequence[float]],
        measured: dict[str, FloatArray],
        soles: dict[str, tuple[FloatArray, FloatArray]],
        lags: dict[str, float] | None = None,
        yields: dict[str, float] | None = None,
    ) -> BalanceHealth:
        """``commanded``: the QP's contact wrenches (at the contact points);
        ``measured``: the feet's ground wrenches (at the sole sites); ``soles``:
        each foot's sole site (position, rotation) now; ``lags``: how far each
        interaction end-effector is from its compliance target [m]; ``yields``:
        how far each compliance's target has yielded [m]."""
        alerts: list[Alert] = []
        saturated = self._saturation(now, tau, alerts)
        self._relaxed(now, qp_status, alerts)
        margin_measured, unknown = self._measured(
            now, contacts, giwc, commanded, measured, soles, alerts
        )
        self._slip(now, contacts, soles, alerts)
        yields = yields or {}
        for name, moved in yields.items():
            if moved >= YIELD_NOTICE:
                alerts.append(
                    Alert(
                        "limb_yield",
                        f"{name.replace('_', ' ')}: its limb cannot hold this force "
                        f"and gives way (let go by {100 * moved:.0f} cm so far); "
                        "the balance counts the force its F/T sensor feels",
                        now,
                        "warning",
                    )
                )
        for name, lag in (lags or {}).items():
            if yields.get(name, 0.0) >= YIELD_NOTICE:
                continue  # the yield says it, in other words
            if lag >= LAG_NOTICE:
                alerts.append(
                    Alert(
                        "hand_lag",
                        f"{name.replace('_', ' ')} is {100 * lag:.0f} cm from where "
                        "its compliance wants it: the force it is told to exert "
                        "(stiffness × distance) may be more than it can",
                        now,
                        "warning",
                    )
                )
        self.health = BalanceHealth(
            margin_commanded, margin_measured, unknown, saturated, tuple(alerts)
        )
        return self.health

    # -- the checks --

    def _saturation(self, now: float, tau: FloatArray, alerts: list[Alert]) -> tuple:
        """Joints at their limits; one alert per limb held there > SATURATION_NOTICE."""
        at_limit = (np.abs(tau) >= self._limits) & self._watched
        since = self._sat_since
        since[at_limit & np.isnan(since)] = now
        since[~at_limit] = np.nan
        limbs: dict[str, list[int]] = {}
        for j in np.flatnonzero(at_limit):
            if now - since[j] >= SATURATION_NOTICE:
                limbs.setdefault(limb_of(self.joint_names[j]), []).append(int(j))
        for limb, joints in limbs.items():
            first = float(np.nanmin(since[joints]))
            held = now - first
            which = ", ".join(
                f"{joint_number(self.joint_names[j])} "
                f"({self._limits[j] / SATURATION_RATIO:.0f} N·m)"
                for j in joints
            )
            consequence = (
                "part of the force the controller commands there is not exerted"
                if "arm" in limb
                else "it bends under the load instead of holding its posture"
            )
            alerts.append(
                Alert(
                    "joint_limit",
                    f"{limb}: joint{'s' if len(joints) > 1 else ''} {which} at the "
                    f"torque limit for {held:.1f} s — it cannot give more, so "
                    f"{consequence}",
                    first,
                    "danger" if held > 5.0 else "warning",
                )
            )
        return tuple(self.joint_names[j] for j in np.flatnonzero(at_limit))

    def _relaxed(self, now: float, status: str | None, alerts: list[Alert]) -> None:
        if status not in ("relaxed", "failed"):
            self._relaxed_since = None
            return
        if self._relaxed_since is None:
            self._relaxed_since = now
        held = now - self._relaxed_since
        if held >= RELAXED_NOTICE:
            alerts.append(
                Alert(
                    "qp_relaxed",
                    f"balance QP relaxed for {held:.1f} s: the contacts cannot carry "
                    "the wrench balance needs, so the controller asks for less",
                    self._relaxed_since,
                    "danger" if held > 1.0 else "warning",
                )
            )

    def _measured(
        self,
        now: float,
        contacts: Sequence[Contact],
        giwc: object,
        commanded: dict[str, Sequence[float]],
        measured: dict[str, FloatArray],
        soles: dict[str, tuple[FloatArray, FloatArray]],
        alerts: list[Alert],
    ) -> tuple[float | None, float]:
        """Margin of the measured contact wrench, and the unknown foot force."""
        origin = np.zeros(3)
        total = np.zeros(6)
        f_cmd = np.zeros(3)
        f_meas = np.zeros(3)
        for c in contacts:
            w_cmd = commanded.get(c.name)
            if w_cmd is not None and c.name not in measured:
                # no sensor (a hand on a wall): take what was commanded
                total += move_moment_point(np.asarray(w_cmd), c.position, origin)
                continue
            if c.name in measured and c.name in soles:
                w = measured[c.name]
                total += move_moment_point(w, soles[c.name][0], origin)
                f_meas += w[:3]
                if w_cmd is not None:
                    f_cmd += np.asarray(w_cmd[:3], dtype=float)
        unknown = float(np.linalg.norm(f_meas - f_cmd))
        self._unknown(now, unknown, alerts)
        if giwc is None or not contacts:
            return None, unknown
        margin = float(giwc.face_distances(total).min())  # type: ignore[attr-defined]
        return (margin if math.isfinite(margin) else None), unknown

    def _unknown(self, now: float, unknown: float, alerts: list[Alert]) -> None:
        if unknown < UNKNOWN_FORCE_NOTICE:
            self._unknown_since = None
            return
        if self._unknown_since is None:
            self._unknown_since = now
        if now - self._unknown_since >= UNKNOWN_FORCE_TIME:
            alerts.append(
                Alert(
                    "unknown_force",
                    f"the feet feel {unknown:.0f} N the controller did not command: "
                    "a force acts that it does not know (a saturated arm, a push)",
                    self._unknown_since,
                    "warning",
                )
            )

    def _slip(
        self,
        now: float,
        contacts: Sequence[Contact],
        soles: dict[str, tuple[FloatArray, FloatArray]],
        alerts: list[Alert],
    ) -> None:
        """How far each balancing foot moved since its contact was made."""
        key = tuple((c.name, c.position.tobytes()) for c in contacts)
        if key != self._placed_key:  # a new stance: the feet are where they are
            self._placed_key = key
            self._placed_time = now
            self._placed = {
                name: (pose[0].copy(), pose[1].copy()) for name, pose in soles.items()
            }
        for c in contacts:
            now_pose, placed = soles.get(c.name), self._placed.get(c.name)
            if now_pose is None or placed is None:
                continue
            slid = float(np.linalg.norm((now_pose[0] - placed[0])[:2]))
            relative = placed[1].T @ now_pose[1]
            turned = math.degrees(math.atan2(relative[1, 0], relative[0, 0]))
            if slid >= SLIP_NOTICE or abs(turned) >= TURN_NOTICE_DEG:
                alerts.append(
                    Alert(
                        "foot_slip",
                        f"{c.name.replace('_', ' ')} slid {1000 * slid:.0f} mm and "
                        f"turned {turned:+.1f}° since it was placed: the controller's "
                        "contact no longer matches the sole (Reset puts it back)",
                        self._placed_time,
                        "danger" if abs(turned) > 5.0 or slid > 0.02 else "warning",
                    )
                )


UNWATCHED = ("gripper",)
"""Joints (by name part) whose saturation is not reported."""
LIMB_WORDS = {
    "arm_left": "left arm",
    "arm_right": "right arm",
    "leg_left": "left leg",
    "leg_right": "right leg",
    "torso": "torso",
    "head": "head",
}
"""Joint name prefix -> limb (TALOS: arm_right_4_joint, torso_2_joint...)."""


def limb_of(joint: str) -> str:
    """``arm_right_4_joint`` -> "right arm"; unknown prefixes: the name itself."""
    for prefix, word in LIMB_WORDS.items():
        if joint.startswith(prefix + "_"):
            return word
    return joint


def joint_number(joint: str) -> str:
    """``arm_right_4_joint`` -> "4 (arm_right_4_joint)"."""
    digits = [part for part in joint.split("_") if part.isdigit()]
    return f"{digits[-1]} ({joint})" if digits else joint


def observe(watch: BalanceWatch, sim: Simulation) -> BalanceHealth:
    """One check of the running loop ``sim`` (in its thread)."""
    s, ctrl = sim.scene, sim.balance_controller
    pot = ctrl.potential
    return watch.check(
        float(sim.data.time),
        s.tau,
        ctrl.last_qp_status,
        pot.margin(s.dynamics.com[:2]) if pot is not None else None,
        ctrl.contacts,
        pot.giwc if pot is not None else None,
        ctrl.last_contact_wrenches(),
        sim.monitor.foot_wrenches(),
        sim.monitor.sole_poses(),
        {
            name: float(
                np.linalg.norm(
                    s.dynamics.frame_position(name) - ctrl.ee[name].target_position
                )
            )
            for name in ctrl.interacting
        },
        {
            name: float(np.linalg.norm(offset))
            for name, offset in ctrl.compliances.offsets.items()
        },
    )
