"""Scenarios: TOML files in ``scenarios/`` describing an experiment, loaded strictly.

A scenario names the robot variant, the objects in the scene, the initial contact
configuration, the controller mode and gains, and timed events::

    description = "…"
    variant = "talos"            # a model variant of models/talos.toml
    duration = 25.0              # [s] for headless runs
    [controller]
    mode = "giwc"                # or "com_compliance"
    gains = { com_stiffness_xy = 1500.0 }
    [contacts]
    balancing = ["left_foot", "right_foot"]
    interacting = ["left_hand", "right_hand"]
    [[objects]]                  # boxes: tables, walls (fixed = true), loads
    name = "table"; size = [0.6, 0.8, 0.72]; position = [0.7, 0, 0.36]
    mass = 50.0; friction = 0.25; fixed = false
    [[events]]                   # sorted by time [s]
    time = 1.0; action = "move"; end_effector = "right_hand"
    target = [0.5, -0.3, 1.0]    # world [m] (or offset = […] from the start pose)
    duration = 2.0

Actions: ``force`` (body, force [N], point [m, body frame], duration [s], ramp [s]),
``clear_forces``, ``move`` (end_effector, target | offset, duration), ``switch``
(configuration), ``mode`` (mode), ``attach`` (object, to: holders from ``world``,
``left_hand``, ``right_hand``, welded at the current pose) and ``release`` (object).
Objects may start ``attached_to`` holders and may not collide with the robot
(``robot_collision = false``, for a box carried between the hands). ``[posture]``
overrides start joint angles [rad] (e.g. ``arm_left_4_joint = -1.2``). Unknown keys
and bad values are errors that name what is allowed; names are file stems only,
never paths.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomllib

from server.control.config import MODES
from server.core.errors import BalanceLabError
from server.core.paths import SCENARIO_DIR
from server.robot.model_loading import SceneObject, load_robot_config

NAME_PATTERN = re.compile(r"^[a-z0-9_]{1,64}$")
END_EFFECTORS = ("left_foot", "right_foot", "left_hand", "right_hand")
MAX_COORDINATE = 50.0
"""Largest accepted |coordinate| [m] in a scenario."""


class ScenarioError(BalanceLabError):
    """A scenario file or name is invalid (the message says what is allowed)."""


@dataclass(frozen=True)
class Event:
    """One timed action of a scenario."""

    time: float
    action: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    variant: str
    duration: float
    mode: str
    gains: dict[str, float]
    balancing: tuple[str, ...]
    interacting: tuple[str, ...]
    objects: tuple[SceneObject, ...]
    events: tuple[Event, ...]
    posture: dict[str, float] = field(default_factory=dict)
    """Joint name -> start angle [rad] replacing the SRDF half-sitting value."""


DEFAULT_SCENARIO = "standing"

_TOP_KEYS = {
    "description",
    "variant",
    "duration",
    "controller",
    "contacts",
    "objects",
    "events",
    "posture",
}
_OBJECT_KEYS = {
    "name",
    "size",
    "position",
    "mass",
    "friction",
    "fixed",
    "rgba",
    "floor_friction",
    "attached_to",
    "robot_collision",
}
HOLDERS = ("world", "left_hand", "right_hand")
"""Who can hold a movable object: a person (``world``) or the hands."""
_ACTION_KEYS = {
    "force": ({"body", "force"}, {"point", "duration", "ramp"}),
    "clear_forces": (set(), set()),
    "move": ({"end_effector", "duration"}, {"target", "offset"}),
    "switch": ({"configuration"}, set()),
    "mode": ({"mode"}, set()),
    "attach": ({"object", "to"}, set()),
    "release": ({"object"}, set()),
}


def scenario_names() -> list[str]:
    """Names of the scenario files in ``scenarios/`` (sorted)."""
    return sorted(
        p.stem for p in SCENARIO_DIR.glob("*.toml") if NAME_PATTERN.match(p.stem)
    )


def scenario_path(name: str) -> Path:
    """The file of scenario ``name``; refuses anything that is not a known name."""
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise ScenarioError(
            f"Scenario name {name!r} is not valid (lowercase letters, digits, '_'); "
            f"available: {', '.join(scenario_names())}"
        )
    path = SCENARIO_DIR / f"{name}.toml"
    if not path.is_file():
        raise ScenarioError(
            f"Unknown scenario '{name}'; available: {', '.join(scenario_names())}"
        )
    return path


def load_scenario(name: str) -> Scenario:
    """Read and validate ``scenarios/<name>.toml``."""
    path = scenario_path(name)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path.name}: not valid TOML: {exc}") from exc
    return parse_scenario(name, raw)


def _keys(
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


def _number(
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


def _holders(value: Any, where: str) -> tuple[str, ...]:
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


def _flag(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{where} must be true or false, got {value!r}")
    return value


def _vector(
    value: Any, where: str, size: int = 3, bound: float = MAX_COORDINATE
) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != size:
        raise ScenarioError(f"{where} must be a list of {size} numbers, got {value!r}")
    return tuple(
        _number(v, f"{where}[{i}]", -bound, bound) for i, v in enumerate(value)
    )


def _names(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(f"{where} must be a list of end-effector names")
    bad = sorted(set(value) - set(END_EFFECTORS))
    if bad:
        raise ScenarioError(
            f"{where}: unknown end-effector(s) {bad}; valid: {', '.join(END_EFFECTORS)}"
        )
    if len(set(value)) != len(value):
        raise ScenarioError(f"{where}: repeated names in {value}")
    return tuple(value)


def parse_scenario(name: str, raw: dict[str, Any]) -> Scenario:
    """Validate a parsed TOML table into a :class:`Scenario`."""
    where = f"scenario '{name}'"
    _keys(raw, _TOP_KEYS, where, {"description", "duration"})
    variants = load_robot_config().variants
    variant = raw.get("variant", "talos")
    if variant not in variants:
        raise ScenarioError(
            f"{where}.variant '{variant}' unknown; valid: {', '.join(variants)}"
        )
    duration = _number(raw["duration"], f"{where}.duration", 0.1, 3600.0)
    ctrl = raw.get("controller", {})
    _keys(ctrl, {"mode", "gains"}, f"{where}.controller")
    mode = ctrl.get("mode", "giwc")
    if mode not in MODES:
        raise ScenarioError(
            f"{where}.controller.mode '{mode}' unknown; valid: {', '.join(MODES)}"
        )
    gains_raw = ctrl.get("gains", {})
    if not isinstance(gains_raw, dict):
        raise ScenarioError(f"{where}.controller.gains must be a table")
    gains = {
        k: _number(v, f"{where}.controller.gains.{k}", 0.0, 1e5)
        for k, v in gains_raw.items()
    }
    contacts = raw.get("contacts", {})
    _keys(contacts, {"balancing", "interacting"}, f"{where}.contacts")
    balancing = _names(
        contacts.get("balancing", ["left_foot", "right_foot"]),
        f"{where}.contacts.balancing",
    )
    interacting = _names(
        contacts.get("interacting", [e for e in END_EFFECTORS if e not in balancing]),
        f"{where}.contacts.interacting",
    )
    if not balancing:
        raise ScenarioError(
            f"{where}.contacts.balancing must name at least one end-effector"
        )
    objects = []
    for i, obj in enumerate(raw.get("objects", [])):
        w = f"{where}.objects[{i}]"
        _keys(obj, _OBJECT_KEYS, w, {"name", "size", "position"})
        oname = obj["name"]
        if not isinstance(oname, str) or not NAME_PATTERN.match(oname):
            raise ScenarioError(f"{w}.name must be lowercase letters, digits and '_'")
        size = _vector(obj["size"], f"{w}.size", bound=10.0)
        if min(size) <= 0:
            raise ScenarioError(f"{w}.size must be positive, got {size}")
        objects.append(
            SceneObject(
                name=oname,
                size=size,  # type: ignore[arg-type]
                position=_vector(obj["position"], f"{w}.position"),  # type: ignore[arg-type]
                mass=_number(obj.get("mass", 1.0), f"{w}.mass", 1e-3, 1000.0),
                friction=_number(obj.get("friction", 0.8), f"{w}.friction", 0.0, 5.0),
                fixed=_flag(obj.get("fixed", False), f"{w}.fixed"),
                attached_to=_holders(obj.get("attached_to", []), f"{w}.attached_to"),
                robot_collision=_flag(
                    obj.get("robot_collision", True), f"{w}.robot_collision"
                ),
                floor_friction=(
                    _number(obj["floor_friction"], f"{w}.floor_friction", 0.0, 5.0)
                    if "floor_friction" in obj
                    else None
                ),
                rgba=_vector(
                    obj.get("rgba", [0.55, 0.42, 0.3, 1.0]), f"{w}.rgba", 4, 1.0
                ),  # type: ignore[arg-type]
            )
        )
    for o in objects:
        if o.fixed and (o.floor_friction is not None or o.attached_to):
            raise ScenarioError(
                f"{where}.objects '{o.name}': floor_friction and attached_to are for "
                "movable objects (fixed = false)"
            )
    movable = [o.name for o in objects if not o.fixed]
    if len({o.name for o in objects}) != len(objects):
        raise ScenarioError(f"{where}.objects: names must be unique")
    events = []
    for i, ev in enumerate(raw.get("events", [])):
        w = f"{where}.events[{i}]"
        if not isinstance(ev, dict) or ev.get("action") not in _ACTION_KEYS:
            raise ScenarioError(f"{w}.action must be one of {', '.join(_ACTION_KEYS)}")
        action = ev["action"]
        required, optional = _ACTION_KEYS[action]
        _keys(ev, {"time", "action"} | required | optional, w, {"time"} | required)
        t = _number(ev["time"], f"{w}.time", 0.0, duration)
        params: dict[str, Any] = {}
        if action == "force":
            params["body"] = str(ev["body"])
            params["force"] = _vector(ev["force"], f"{w}.force", bound=2500.0)
            if "point" in ev:
                params["point"] = _vector(ev["point"], f"{w}.point", bound=1.0)
            if "duration" in ev:
                params["duration"] = _number(
                    ev["duration"], f"{w}.duration", 1e-3, 3600.0
                )
            params["ramp"] = _number(ev.get("ramp", 0.0), f"{w}.ramp", 0.0, 60.0)
        elif action == "move":
            if action == "move" and ("target" in ev) == ("offset" in ev):
                raise ScenarioError(f"{w}: give exactly one of 'target' or 'offset'")
            params["end_effector"] = _names([ev["end_effector"]], f"{w}.end_effector")[
                0
            ]
            key = "target" if "target" in ev else "offset"
            params[key] = _vector(ev[key], f"{w}.{key}")
            params["duration"] = _number(ev["duration"], f"{w}.duration", 1e-3, 600.0)
        elif action == "switch":
            params["configuration"] = _names(ev["configuration"], f"{w}.configuration")
            if not params["configuration"]:
                raise ScenarioError(f"{w}.configuration must not be empty")
        elif action in ("attach", "release"):
            if ev["object"] not in movable:
                raise ScenarioError(
                    f"{w}.object must be a movable object of this scenario: "
                    f"{', '.join(movable) or 'none'}"
                )
            params["object"] = ev["object"]
            params["to"] = _holders(ev["to"], f"{w}.to") if action == "attach" else ()
        elif action == "mode":
            if ev["mode"] not in MODES:
                raise ScenarioError(f"{w}.mode must be one of {', '.join(MODES)}")
            params["mode"] = ev["mode"]
        events.append(Event(t, action, params))
    events.sort(key=lambda e: e.time)
    posture_raw = raw.get("posture", {})
    if not isinstance(posture_raw, dict):
        raise ScenarioError(f"{where}.posture must be a table of joint angles")
    posture = {
        str(k): _number(v, f"{where}.posture.{k}", -math.pi, math.pi)
        for k, v in posture_raw.items()
    }
    return Scenario(
        name=name,
        description=str(raw["description"]),
        variant=variant,
        duration=duration,
        mode=mode,
        gains=gains,
        balancing=balancing,
        interacting=interacting,
        objects=tuple(objects),
        events=tuple(events),
        posture=posture,
    )
