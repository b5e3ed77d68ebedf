"""What the balancing controller reports about its last tick, typed.

The panel, the API and the plots read these values. :class:`ControllerDiagnostics`
has one documented field per value; :meth:`ControllerDiagnostics.as_json` gives the
string-keyed dict that the snapshot carries today, key for key, so its readers can
move to the fields one at a time.

Pure: this module imports only the standard library, so the view and the API can
import it without the rest of :mod:`server.control` (Pinocchio, piqp).

Wrenches are (f_x, f_y, f_z, τ_x, τ_y, τ_z) [N, N·m] acting on the robot, in world
axes; the mappings below are read-only by convention (plain dicts, so that the
object pickles across processes).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

Wrench = tuple[float, float, float, float, float, float]
"""(f_x, f_y, f_z, τ_x, τ_y, τ_z) [N, N·m]."""


@dataclass(frozen=True)
class SwitchDiagnostics:
    """The state of a running contact switch (Algorithm 1)."""

    phase: str
    """``approach``, ``blend``, ``settle`` or ``done``."""
    alpha: float
    """Blend parameter α ∈ [0, 1] of eq. (17)."""
    h_cs: float | None
    """H_cs of eq. (17) [(N·m)²]; None before its first evaluation."""
    source: tuple[str, ...]
    """Balancing end-effectors before the switch (Υ1)."""
    target: tuple[str, ...]
    """Balancing end-effectors after the switch (Υ2)."""
    com_opt_source: tuple[float, float]
    """Optimal CoM (x, y) of Υ1 (eq. 16) [m]."""
    com_opt_target: tuple[float, float]
    """Optimal CoM (x, y) of Υ2 (eq. 16) [m]."""

    def as_json(self) -> dict[str, Any]:
        return {
            "phase": self.phase,
            "alpha": self.alpha,
            "h_cs": self.h_cs,
            "source": list(self.source),
            "target": list(self.target),
            "com_opt_source": list(self.com_opt_source),
            "com_opt_target": list(self.com_opt_target),
        }


@dataclass(frozen=True)
class ControllerDiagnostics:
    """The controller's mode and, once it has ticked, that tick's values.

    Before the first tick, and after a tick that failed, only :attr:`mode` (and
    ``qp_status = "error"`` for the failure) is set: :attr:`ticked` is False and
    every other field is None.
    """

    mode: str
    """Controller mode (``server.control.config.MODES``)."""
    balancing: tuple[str, ...] | None = None
    """Balancing end-effectors, in the QP's order."""
    interacting: tuple[str, ...] | None = None
    """End-effectors under an interaction compliance."""
    potential: float | None = None
    """H (eq. 13) at the CoM [1/N]; +inf outside the GIWC."""
    margin: float | None = None
    """min_i d_i (eq. 11) at the CoM [N]; ≤ 0 outside the GIWC."""
    feasible: bool | None = None
    """The CoM is strictly inside the GIWC (all d_i > 0)."""
    qp_status: str | None = None
    """``ok``, ``relaxed``, ``failed`` or ``no_contacts`` (the wrench QP), or
    ``error`` when the tick raised."""
    slack_norm: float | None = None
    """How much of eq. (5) the QP could not meet [N, N·m]."""
    qp_iterations: int | None = None
    """piqp iterations of the tick; 0 when the active-set shortcut answered."""
    tick_us: float | None = None
    """Wall time of the whole tick [µs]."""
    dynamics_us: float | None = None
    """Pinocchio update [µs]."""
    potential_us: float | None = None
    """Interaction compliances, H, ∇H and the CoM law [µs]."""
    qp_us: float | None = None
    """Wrench QP [µs]."""
    torques_us: float | None = None
    """Torques of eq. (7), posture task and clamping [µs]."""
    com_force: Wrench | None = None
    """F_c, the wrench commanded at the CoM (world axes, moment about the CoM)."""
    com_desired: tuple[float, float, float] | None = None
    """The fixed desired CoM [m] in ``com_compliance`` mode; None in ``giwc``."""
    k_b: float | None = None
    """Gradient gain k_b of eq. (15) [N²·m]."""
    contact_wrenches: Mapping[str, Wrench] | None = None
    """Balancing wrench of each QP contact, at its contact point."""
    switch: SwitchDiagnostics | None = None
    """The running contact switch, or None."""
    candidate_potentials: Mapping[str, float] | None = None
    """H at the CoM of each candidate configuration (names joined by ``+``)."""
    interaction_wrenches: Mapping[str, Wrench] | None = None
    """F_int of each interacting end-effector, at its frame origin: −F_cmd, what
    its spring commands (the torques of eq. 7 make it)."""
    law_interaction_wrenches: Mapping[str, Wrench] | None = None
    """F_int as the balancing law counts it in the GIWC (eq. 9, 12), at the frame
    origin: −F_cmd, or blended with the F/T reading while a limb gives way (its
    spring has yielded, so −F_cmd no longer carries the push)."""
    actuation_aware: bool = False
    """The contact sets include the limbs' actuation sets (eq. A2)."""
    normal_force_caps: Mapping[str, float | None] | None = None
    """Each balancing contact's normal-force bound in the GIWC [N] (None:
    unbounded); a hand's is its arm's derived cap when actuation-aware."""
    limb_torque_ratios: Mapping[str, float] | None = None
    """Each balancing contact's limb: max over its joints of |τ| / effort limit
    this tick (1 = a joint at its limit)."""

    @property
    def ticked(self) -> bool:
        """True when the fields describe a computed tick."""
        return self.balancing is not None

    def as_json(self) -> dict[str, Any]:
        """The values as the JSON-ready dict the snapshot has carried so far."""
        if not self.ticked:
            out: dict[str, Any] = {"mode": self.mode}
            if self.qp_status is not None:
                out["qp_status"] = self.qp_status
            return out
        assert self.balancing is not None and self.interacting is not None
        return {
            "mode": self.mode,
            "balancing": list(self.balancing),
            "interacting": list(self.interacting),
            "potential": self.potential,
            "margin": self.margin,
            "feasible": self.feasible,
            "qp_status": self.qp_status,
            "slack_norm": self.slack_norm,
            "qp_iterations": self.qp_iterations,
            "tick_us": self.tick_us,
            "dynamics_us": self.dynamics_us,
            "potential_us": self.potential_us,
            "qp_us": self.qp_us,
            "torques_us": self.torques_us,
            "com_force": _list(self.com_force),
            "com_desired": _list(self.com_desired),
            "k_b": self.k_b,
            "contact_wrenches": _lists(self.contact_wrenches),
            "switch": self.switch.as_json() if self.switch is not None else None,
            "candidate_potentials": dict(self.candidate_potentials or {}),
            "interaction_wrenches": _lists(self.interaction_wrenches),
            "law_interaction_wrenches": _lists(self.law_interaction_wrenches),
            "actuation_aware": self.actuation_aware,
            "normal_force_caps": dict(self.normal_force_caps or {}),
            "limb_torque_ratios": dict(self.limb_torque_ratios or {}),
        }


def _list(values: tuple[float, ...] | None) -> list[float] | None:
    return None if values is None else list(values)


def _lists(
    wrenches: Mapping[str, tuple[float, ...]] | None,
) -> dict[str, list[float]]:
    return {name: list(w) for name, w in (wrenches or {}).items()}
