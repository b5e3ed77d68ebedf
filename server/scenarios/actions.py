"""The timed actions a scenario's ``[[events]]`` describe, as typed values."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ForceAction:
    """``force``: a force on a robot link (replaces this body's scenario force)."""

    body: str
    force: tuple[float, float, float]
    point: tuple[float, float, float] | None = None
    """[m] in the body frame; None = the body origin."""
    duration: float | None = None
    ramp: float = 0.0
    """[s] to ramp up from zero."""


@dataclass(frozen=True)
class ClearForcesAction:
    """``clear_forces``: remove every external force."""


@dataclass(frozen=True)
class MoveAction:
    """``move``: an end-effector's compliance target along a line, to ``target``
    (world) or by ``offset`` from its start pose [m]."""

    end_effector: str
    duration: float
    target: tuple[float, float, float] | None = None
    offset: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class SwitchAction:
    """``switch``: start Algorithm 1 towards ``configuration``."""

    configuration: tuple[str, ...]


@dataclass(frozen=True)
class ModeAction:
    """``mode``: the controller mode."""

    mode: str


@dataclass(frozen=True)
class AttachAction:
    """``attach`` (to the holders) or ``release`` (``to`` empty) an object."""

    object: str
    to: tuple[str, ...] = ()


Action = (
    ForceAction
    | ClearForcesAction
    | MoveAction
    | SwitchAction
    | ModeAction
    | AttachAction
)


@dataclass(frozen=True)
class Event:
    """One timed action of a scenario."""

    time: float
    action: Action

    @property
    def name(self) -> str:
        """The action's name in the scenario file (``force``, ``move``…)."""
        return _ACTION_NAMES[type(self.action)]


_ACTION_NAMES: dict[type, str] = {
    ForceAction: "force",
    ClearForcesAction: "clear_forces",
    MoveAction: "move",
    SwitchAction: "switch",
    ModeAction: "mode",
    AttachAction: "attach",
}
