"""Configuration of the balancing controller: modes, gains, contact parameters and
the end-effectors it commands.

The controller modes are defined here and only here (:data:`MODES`, checked by
:func:`checked_mode`). Gains can be changed at run time (``POST /api/controller``);
:meth:`BalanceGains.updated` validates a change and names the valid gains. Contact
parameters are those of eq. (6), per kind of balancing end-effector.

Needs only numpy and :mod:`server.core`: the view and the API import it without
Pinocchio or piqp.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Literal, get_args

import numpy as np

from server.core.errors import ControlError
from server.core.types import FloatArray

Mode = Literal["giwc", "com_compliance"]
"""``giwc``: the paper's law, eq. (15); ``com_compliance``: a spring to a fixed CoM
(ref. [5]), the baseline to compare with."""
MODES: tuple[Mode, ...] = get_args(Mode)
"""Every controller mode, in the order the GUI lists them."""


def checked_mode(mode: str) -> Mode:
    """``mode`` if it is a controller mode, else :class:`ControlError` naming them."""
    if mode not in MODES:
        raise ControlError(
            f"Unknown controller mode '{mode}'; valid: {', '.join(MODES)}"
        )
    return mode  # type: ignore[return-value]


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
    """Hip orientation spring about the horizontal axes (roll, pitch) [N·m/rad]."""
    orientation_damping: float = 80.0
    """[N·m·s/rad]"""
    yaw_stiffness: float = 120.0
    """Hip orientation spring about the vertical axis [N·m/rad]. Softer than roll
    and pitch: what the soles can carry about z is small (a few tens of N·m once
    the CoP nears a sole's edge), and a stiff yaw spring, meeting a pull that
    turns the robot, asks them for hundreds and spins them round (README,
    "Balance that lasts"). Turning on the spot does not tip the robot over."""
    yaw_damping: float = 16.0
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
    measured_interaction: float = 1.0
    """β in [0, 1]: for an interaction limb that gives way (``arm_yield_force``)
    and touches nothing, the wrench the balancing law (eq. 5, 9) uses is
    (1 − β)(−F_cmd) + β F_meas, F_meas its F/T reading (low-pass filtered); every
    other keeps −F_cmd (server/control/interaction_compliance.py says why). 1
    (default): what really acts on a limb that gave way; 0: the paper's −F_cmd
    always. Limbs within their effort limits never give way, so until one does
    the default is the paper's law."""
    arm_yield_force: float = 100.0
    """[N] A free interaction limb whose joints sit at their effort limits while
    its spring asks for more than this gives way: its compliance's target follows
    the end-effector as long as it stays saturated (the limb goes limp instead
    of asking for torque it has not got, which would act on the whole body
    through eq. 7). 100 N (default) is above TALOS's arms (about 85–90 N
    backwards at one hand). 0: never yields (the paper)."""

    def updated(self, changes: dict[str, float]) -> BalanceGains:
        """A copy with ``changes`` applied; unknown names or bad values raise."""
        valid = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise ControlError(
                f"Unknown gain(s) {unknown}; valid gains: {', '.join(sorted(valid))}"
            )
        for name, value in changes.items():
            if (
                not isinstance(value, int | float)
                or not np.isfinite(value)
                or value < 0
                or value > 1e5
            ):
                raise ControlError(
                    f"Gain '{name}' must be a number in [0, 1e5], got {value!r}"
                )
        share = changes.get("measured_interaction", 0.0)
        if not 0 <= share <= 1:
            raise ControlError(
                f"Gain 'measured_interaction' must be in [0, 1], got {share!r}"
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
    sole_share: tuple[float, float] = (1.0, 1.0)
    """Shares of the sole's half-length and half-width the controller uses (the
    CoP is kept inside this rectangle; the rest is a safety margin)."""


# A 10 % sole margin (1.05 cm of the half-length, 0.65 cm of the half-width): a
# CoP asked for right at the heel's edge rocks the soft MuJoCo foot onto it, and a
# foot on its edge carries little yaw moment: −100 N at once on one hand spun the
# soles round and TALOS fell (README, "Balance that lasts").
FOOT_CONTACT = ContactParameters(
    friction=0.7, min_normal_force=50.0, sole_share=(0.9, 0.9)
)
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
