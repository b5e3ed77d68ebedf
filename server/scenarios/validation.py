"""Strict checks of values read from a scenario file: each error names the place
(``scenario 'x'.objects[0].mass``) and what would be valid."""

from __future__ import annotations

import math
from typing import Any

from server.core.errors import BalanceLabError
from server.robot.config import load_robot_config

MAX_COORDINATE = 50.0
"""Largest accepted |coordinate| [m] in a scenario."""
HOLDERS = ("world",) + load_robot_config().end_effector_names("hand")
"""Who can hold a movable object: a person (``world``) or the robot's hands."""


class ScenarioError(BalanceLabError):
    """A scenario file or name is invalid (the message says what is allowed)."""


def keys(
    table: dict, allowed: set[str], where: str, required: set[str] = frozenset()
) -> None:
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(
            f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}"
        )
    missing = sorted(required - set(table))
    if missing:
        raise ScenarioError(f"{where}: missing key(s) {missing}")


def number(
    value: Any, where: str, low: float = -math.inf, high: float = math.inf
) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
    ):
        raise ScenarioError(f"{where} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise ScenarioError(f"{where} must be in [{low}, {high}], got {value}")
    return float(value)


def holders(value: Any, where: str) -> tuple[str, ...]:
    if (
        not isinstance(value, list)
        or any(v not in HOLDERS for v in value)
        or len(set(value)) != len(value)
    ):
        raise ScenarioError(
            f"{where} must be a list of distinct names from {list(HOLDERS)}, "
            f"got {value!r}"
        )
    return tuple(value)


def flag(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{where} must be true or false, got {value!r}")
    return value


def vector(
    value: Any, where: str, size: int = 3, bound: float = MAX_COORDINATE
) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != size:
        raise ScenarioError(f"{where} must be a list of {size} numbers, got {value!r}")
    return tuple(number(v, f"{where}[{i}]", -bound, bound) for i, v in enumerate(value))
