"""Automatic contact switching: Algorithm 1 of the paper with eq. (16)–(18).

To move the support from configuration Υ1 to Υ2 (all end-effectors of both already
in contact), compute for each its optimal CoM and balancing wrench (eq. 16, the
argmin of H on its GIWC, then eq. 12), and drive the balancing wrench from
w_opt,1 to w_opt,2 with the quadratic potential of eq. (17)

    H_cs = |w_d(α) − w_bal(x_c)|²,   w_d(α) = (1 − α) w_opt,1 + α w_opt,2,

and the CoM law of eq. (18), F_c,cs = −k_cs ∂H_cs/∂(x_c, y_c) − D ẋ_c. Phases as in
Algorithm 1: ``approach`` (w_d = w_opt,1 until H_cs ≤ ε_Hcs), ``blend`` (α grows by
ε_α per tick), ``settle`` (w_d = w_opt,2 until H_cs ≤ ε_Hcs), then back to eq. (15)
on Υ2.

Only the moment rows of w_bal depend on the CoM (eq. 12): ∂w_bal/∂x_c =
(0, 0, 0, 0, −mg, 0), ∂w_bal/∂y_c = (0, 0, 0, mg, 0, 0), so ∇H_cs = 2 m g (e_τy, −e_τx)
with e = w_d − w_bal, and ∇²H_cs = 2 (m g)² I. (H_cs is taken over these two rows:
the others do not depend on the CoM, so they would only add an unreachable floor
to the threshold test of Algorithm 1.) We take k_cs = K_xy / (2 (m g)²): the
switching law is exactly as stiff as the CoM compliance.

Beyond the paper: during the switch the QP (eq. 4–6) balances on the union of both
configurations. A contact that joins (in Υ2 only) keeps its wrench set and has its QP
weight scaled by 1/α²; one that leaves (in Υ1 only) keeps full weight while the CoM
moves (approach, blend) and is unloaded in the settle phase (wrench set and weight
scaled by s and 1/s², s → 0 over UNLOAD_TIME), which ends only once it carries under
2 % of m g — so the final handover to Υ2 has no jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from server.control.diagnostics import SwitchDiagnostics
from server.core.errors import ControlError
from server.core.types import FloatArray
from server.stability.balance_potential import BalancePotential

Phase = Literal["approach", "blend", "settle", "done"]

BLEND_DURATION = 3.0
"""Time for α to go from 0 to 1 [s]: ε_α = dt / BLEND_DURATION."""
SETTLE_DISTANCE = 0.01
"""ε_Hcs expressed as a CoM distance δ [m]: ε_Hcs = (m g δ)² [(N·m)²]."""
MIN_SHARE = 1e-3
"""Smallest share of a joining/leaving contact's wrench set (keeps the QP regular)."""
PHASE_TIMEOUT = 3.0
"""An approach (or settle) phase whose H_cs has not converged after this long counts
as converged [s]."""
UNLOAD_TIME = 2.0
"""Time over which a leaving contact's share goes to zero in the settle phase [s]."""
UNLOADED_SHARE = 0.02
"""The settle phase ends once the leaving contacts carry under 2 % of m g."""
SETTLE_TIMEOUT = 10.0
"""The settle phase ends after this long whatever the load [s]."""


@dataclass
class ContactSwitch:
    """The state of one switch Υ1 → Υ2 (Algorithm 1)."""

    source: tuple[str, ...]
    target: tuple[str, ...]
    w_opt_source: FloatArray
    """(6,) w_opt,1 at the world origin [N, N·m]."""
    w_opt_target: FloatArray
    """(6,) w_opt,2 at the world origin [N, N·m]."""
    com_opt_source: FloatArray
    com_opt_target: FloatArray
    weight: float
    """m g [N]."""
    dt: float
    """Control period [s]."""
    phase: Phase = "approach"
    alpha: float = 0.0
    h_cs: float = math.inf
    phase_time: float = 0.0
    union: tuple[str, ...] = field(default=())
    leaving_load: float = 0.0
    """Normal force the QP still puts on the leaving contacts [N] (set each tick)."""

    def __post_init__(self) -> None:
        self.union = tuple(dict.fromkeys((*self.source, *self.target)))

    @property
    def epsilon_alpha(self) -> float:
        return self.dt / BLEND_DURATION

    @property
    def epsilon_h(self) -> float:
        return (self.weight * SETTLE_DISTANCE) ** 2

    def desired_wrench(self) -> FloatArray:
        """w_d of eq. (17) for the current phase and α."""
        if self.phase == "approach":
            return self.w_opt_source
        if self.phase in ("settle", "done"):
            return self.w_opt_target
        return (1.0 - self.alpha) * self.w_opt_source + self.alpha * self.w_opt_target

    def com_force(
        self,
        w_bal: FloatArray,
        com_velocity_xy: FloatArray,
        stiffness_xy: float,
        damping_xy: float,
    ) -> FloatArray:
        """F_c,cs of eq. (18) (2,) [N], and advance Algorithm 1 by one tick."""
        e = self.desired_wrench() - w_bal
        # Only the moment rows τ_x, τ_y of w_bal depend on the CoM (eq. 12); the other
        # rows follow the interaction forces, which no CoM motion changes. They are
        # left out of H_cs so that its threshold ε_Hcs stays reachable.
        self.h_cs = float(e[3] * e[3] + e[4] * e[4])
        mg = self.weight
        grad = 2.0 * mg * np.array([e[4], -e[3]])  # ∂H_cs/∂(x_c, y_c)
        k_cs = stiffness_xy / (2.0 * mg * mg)
        force = -k_cs * grad - damping_xy * com_velocity_xy
        self._advance()
        return force

    def _advance(self) -> None:
        self.phase_time += self.dt
        if self.phase == "approach":
            if self.h_cs <= self.epsilon_h or self.phase_time > PHASE_TIMEOUT:
                self.phase, self.alpha, self.phase_time = "blend", 0.0, 0.0
        elif self.phase == "blend":
            self.alpha = min(1.0, self.alpha + self.epsilon_alpha)
            if self.alpha >= 1.0:
                self.phase, self.phase_time = "settle", 0.0
        elif self.phase == "settle":
            # Beyond Algorithm 1: the leaving contacts must also be (almost) unloaded,
            # so that dropping them from the QP is no jump.
            # Once they are unloaded and their share is down to MIN_SHARE, end at
            # once: a "balancing" foot that carries nothing has no friction left and
            # drifts under the leg's torques (it slid 9 cm inwards while H_cs
            # converged), so the foot would not be where it left the floor.
            unloaded = self.leaving_load <= UNLOADED_SHARE * self.weight
            converged = (
                self.h_cs <= self.epsilon_h
                or self.phase_time > PHASE_TIMEOUT
                or self.phase_time >= UNLOAD_TIME
            )
            if (converged and unloaded) or self.phase_time > SETTLE_TIMEOUT:
                self.phase = "done"

    def contact_shares(self) -> dict[str, float]:
        """Share of its wrench set (and 1/share of its QP weight) per union contact.

        Leaving contacts: (1 − α); joining ones: α (their minimum normal force is
        kept, see WrenchDistributionQP.set_shares, so a hand keeps pressing)."""
        alpha = {"approach": 0.0, "blend": self.alpha, "settle": 1.0, "done": 1.0}[
            self.phase
        ]
        shares = {}
        for name in self.union:
            if name in self.source and name in self.target:
                shares[name] = 1.0
            elif name in self.target:
                shares[name] = max(MIN_SHARE, alpha)
            elif self.phase == "settle":
                # unload only once the CoM has moved (approach, blend): before, the
                # leaving contact is what lets the CoM move at all
                shares[name] = max(MIN_SHARE, 1.0 - self.phase_time / UNLOAD_TIME)
            elif self.phase == "done":
                shares[name] = MIN_SHARE
            else:
                shares[name] = 1.0
        return shares

    def diagnostics(self) -> SwitchDiagnostics:
        sx, sy = self.com_opt_source.tolist()
        tx, ty = self.com_opt_target.tolist()
        return SwitchDiagnostics(
            phase=self.phase,
            alpha=self.alpha,
            h_cs=self.h_cs if math.isfinite(self.h_cs) else None,
            source=tuple(self.source),
            target=tuple(self.target),
            com_opt_source=(sx, sy),
            com_opt_target=(tx, ty),
        )

    def as_json(self) -> dict[str, object]:
        return self.diagnostics().as_json()


def plan_switch(
    source: tuple[str, ...],
    target: tuple[str, ...],
    source_potential: BalancePotential,
    target_potential: BalancePotential,
    remaining_interaction: FloatArray,
    com_xy: FloatArray,
    weight: float,
    dt: float,
) -> ContactSwitch:
    """The switch Υ1 → Υ2 from the optima of both configurations (eq. 16, 12).

    Both potentials take ``remaining_interaction`` (6,), the interaction wrench at
    the world origin that stays once the joining end-effectors balance; each is
    minimized from ``com_xy`` (2,) [m]. Raises :class:`ControlError` when either
    configuration has no feasible CoM (the potentials keep the new interaction
    wrench: the caller restores it).
    """
    source_potential.update_interaction_wrench_at_origin(remaining_interaction)
    source_opt = source_potential.argmin(com_xy)
    target_potential.update_interaction_wrench_at_origin(remaining_interaction)
    target_opt = target_potential.argmin(com_xy)
    if not target_opt.feasible or target_opt.com_xy is None:
        raise ControlError(
            f"No CoM position balances the robot on {list(target)} under the "
            "current interaction forces"
        )
    if not source_opt.feasible or source_opt.com_xy is None:
        raise ControlError("The current configuration has no feasible CoM")
    return ContactSwitch(
        source=source,
        target=target,
        w_opt_source=source_potential.balancing_wrench(source_opt.com_xy),
        w_opt_target=target_potential.balancing_wrench(target_opt.com_xy),
        com_opt_source=source_opt.com_xy,
        com_opt_target=target_opt.com_xy,
        weight=weight,
        dt=dt,
    )
