"""Scenarios: TOML files in ``scenarios/`` describing an experiment, loaded strictly.

A scenario names the robot variant, the objects in the scene, the initial contact
configuration, the controller mode and gains, and timed events::

    description = "…"
    variant = "talos"            # a model variant of models/talos.toml
    duration = 25.0              # [s] for headless runs
    [controller]
    mode = "giwc"                # or "com_compliance"
    gains = { com_stiffness_xy = 1500.0 }
    actuation_aware = false      # the limbs' joint limits in the contact sets
    auto_contacts = false        # the automatic contact choice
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
from server.core.paths import SCENARIO_DIR
from server.robot.config import SceneObject, load_robot_config
from server.scenarios.actions import (
    AttachAction,
    ClearForcesAction,
    Event,
    ForceAction,
    ModeAction,
    MoveAction,
    SwitchAction,
)
from server.scenarios.validation import (
    ScenarioError,
    flag,
    holders,
    keys,
    number,
    vector,
)

NAME_PATTERN = re.compile(r"^[a-z0-9_]{1,64}$")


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
    actuation_aware: bool = False
    """``[controller] actuation_aware``: the limbs' actuation sets (beyond the
    paper, server/stability/actuation.py)."""
    auto_contacts: bool = False
    """``[controller] auto_contacts``: the automatic contact choice."""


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


def _end_effectors() -> tuple[str, ...]:
    return tuple(ee.name for ee in load_robot_config().end_effectors)


def _names(value: Any, where: str) -> tuple[str, ...]:
    valid = _end_effectors()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(f"{where} must be a list of end-effector names")
    bad = sorted(set(value) - set(valid))
    if bad:
        raise ScenarioError(
            f"{where}: unknown end-effector(s) {bad}; valid: {', '.join(valid)}"
        )
    if len(set(value)) != len(value):
        raise ScenarioError(f"{where}: repeated names in {value}")
    return tuple(value)


def parse_scenario(name: str, raw: dict[str, Any]) -> Scenario:
    """Validate a parsed TOML table into a :class:`Scenario`."""
    where = f"scenario '{name}'"
    keys(raw, _TOP_KEYS, where, {"description", "duration"})
    variants = load_robot_config().variants
    variant = raw.get("variant", "talos")
    if variant not in variants:
        raise ScenarioError(
            f"{where}.variant '{variant}' unknown; valid: {', '.join(variants)}"
        )
    duration = number(raw["duration"], f"{where}.duration", 0.1, 3600.0)
    controller = raw.get("controller", {})
    mode, gains = _controller(controller, f"{where}.controller")
    balancing, interacting = _contacts(raw.get("contacts", {}), f"{where}.contacts")
    objects = _objects(raw.get("objects", []), f"{where}.objects")
    movable = tuple(o.name for o in objects if not o.fixed)
    events = [
        _event(ev, f"{where}.events[{i}]", duration, movable)
        for i, ev in enumerate(raw.get("events", []))
    ]
    events.sort(key=lambda e: e.time)
    return Scenario(
        name=name,
        description=str(raw["description"]),
        variant=variant,
        duration=duration,
        mode=mode,
        gains=gains,
        balancing=balancing,
        interacting=interacting,
        objects=objects,
        events=tuple(events),
        posture=_posture(raw.get("posture", {}), f"{where}.posture"),
        actuation_aware=_flag(controller, "actuation_aware", f"{where}.controller"),
        auto_contacts=_flag(controller, "auto_contacts", f"{where}.controller"),
    )


def _flag(table: dict, key: str, where: str) -> bool:
    value = table.get(key, False)
    if not isinstance(value, bool):
        raise ScenarioError(f"{where}.{key} must be true or false, got {value!r}")
    return value


def _controller(ctrl: Any, where: str) -> tuple[str, dict[str, float]]:
    keys(ctrl, {"mode", "gains", "actuation_aware", "auto_contacts"}, where)
    mode = ctrl.get("mode", "giwc")
    if mode not in MODES:
        raise ScenarioError(f"{where}.mode '{mode}' unknown; valid: {', '.join(MODES)}")
    gains_raw = ctrl.get("gains", {})
    if not isinstance(gains_raw, dict):
        raise ScenarioError(f"{where}.gains must be a table")
    gains = {k: number(v, f"{where}.gains.{k}", 0.0, 1e5) for k, v in gains_raw.items()}
    return mode, gains


def _contacts(contacts: Any, where: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(balancing, interacting); the defaults: the feet balance, the rest interact."""
    keys(contacts, {"balancing", "interacting"}, where)
    config = load_robot_config()
    feet = [ee.name for ee in config.end_effectors if ee.kind == "foot"]
    balancing = _names(contacts.get("balancing", feet), f"{where}.balancing")
    others = [e for e in _end_effectors() if e not in balancing]
    interacting = _names(contacts.get("interacting", others), f"{where}.interacting")
    if not balancing:
        raise ScenarioError(f"{where}.balancing must name at least one end-effector")
    return balancing, interacting


def _objects(raw: Any, where: str) -> tuple[SceneObject, ...]:
    if not isinstance(raw, list):
        raise ScenarioError(f"{where} must be a list of tables")
    objects = tuple(_object(obj, f"{where}[{i}]") for i, obj in enumerate(raw))
    for o in objects:
        if o.fixed and (o.floor_friction is not None or o.attached_to):
            raise ScenarioError(
                f"{where} '{o.name}': floor_friction and attached_to are for "
                "movable objects (fixed = false)"
            )
    if len({o.name for o in objects}) != len(objects):
        raise ScenarioError(f"{where}: names must be unique")
    return objects


def _object(obj: Any, w: str) -> SceneObject:
    keys(obj, _OBJECT_KEYS, w, {"name", "size", "position"})
    oname = obj["name"]
    if not isinstance(oname, str) or not NAME_PATTERN.match(oname):
        raise ScenarioError(f"{w}.name must be lowercase letters, digits and '_'")
    size = vector(obj["size"], f"{w}.size", bound=10.0)
    if min(size) <= 0:
        raise ScenarioError(f"{w}.size must be positive, got {size}")
    return SceneObject(
        name=oname,
        size=size,  # type: ignore[arg-type]
        position=vector(obj["position"], f"{w}.position"),  # type: ignore[arg-type]
        mass=number(obj.get("mass", 1.0), f"{w}.mass", 1e-3, 1000.0),
        friction=number(obj.get("friction", 0.8), f"{w}.friction", 0.0, 5.0),
        fixed=flag(obj.get("fixed", False), f"{w}.fixed"),
        attached_to=holders(obj.get("attached_to", []), f"{w}.attached_to"),
        robot_collision=flag(obj.get("robot_collision", True), f"{w}.robot_collision"),
        floor_friction=(
            number(obj["floor_friction"], f"{w}.floor_friction", 0.0, 5.0)
            if "floor_friction" in obj
            else None
        ),
        rgba=vector(obj.get("rgba", [0.55, 0.42, 0.3, 1.0]), f"{w}.rgba", 4, 1.0),  # type: ignore[arg-type]
    )


def _event(ev: Any, w: str, duration: float, movable: tuple[str, ...]) -> Event:
    if not isinstance(ev, dict) or ev.get("action") not in _ACTION_KEYS:
        raise ScenarioError(f"{w}.action must be one of {', '.join(_ACTION_KEYS)}")
    name = ev["action"]
    required, optional = _ACTION_KEYS[name]
    keys(ev, {"time", "action"} | required | optional, w, {"time"} | required)
    t = number(ev["time"], f"{w}.time", 0.0, duration)
    return Event(t, _ACTION_PARSERS[name](ev, w, movable))


def _force_action(ev: dict, w: str, movable: tuple[str, ...]) -> ForceAction:
    return ForceAction(
        body=str(ev["body"]),
        force=vector(ev["force"], f"{w}.force", bound=2500.0),  # type: ignore[arg-type]
        point=vector(ev["point"], f"{w}.point", bound=1.0) if "point" in ev else None,  # type: ignore[arg-type]
        duration=number(ev["duration"], f"{w}.duration", 1e-3, 3600.0)
        if "duration" in ev
        else None,
        ramp=number(ev.get("ramp", 0.0), f"{w}.ramp", 0.0, 60.0),
    )


def _move_action(ev: dict, w: str, movable: tuple[str, ...]) -> MoveAction:
    if ("target" in ev) == ("offset" in ev):
        raise ScenarioError(f"{w}: give exactly one of 'target' or 'offset'")
    key = "target" if "target" in ev else "offset"
    return MoveAction(
        end_effector=_names([ev["end_effector"]], f"{w}.end_effector")[0],
        duration=number(ev["duration"], f"{w}.duration", 1e-3, 600.0),
        **{key: vector(ev[key], f"{w}.{key}")},  # type: ignore[arg-type]
    )


def _switch_action(ev: dict, w: str, movable: tuple[str, ...]) -> SwitchAction:
    configuration = _names(ev["configuration"], f"{w}.configuration")
    if not configuration:
        raise ScenarioError(f"{w}.configuration must not be empty")
    return SwitchAction(configuration)


def _attach_action(ev: dict, w: str, movable: tuple[str, ...]) -> AttachAction:
    if ev["object"] not in movable:
        raise ScenarioError(
            f"{w}.object must be a movable object of this scenario: "
            f"{', '.join(movable) or 'none'}"
        )
    to = holders(ev["to"], f"{w}.to") if ev["action"] == "attach" else ()
    return AttachAction(ev["object"], to)


def _mode_action(ev: dict, w: str, movable: tuple[str, ...]) -> ModeAction:
    if ev["mode"] not in MODES:
        raise ScenarioError(f"{w}.mode must be one of {', '.join(MODES)}")
    return ModeAction(ev["mode"])


_ACTION_PARSERS = {
    "force": _force_action,
    "clear_forces": lambda ev, w, movable: ClearForcesAction(),
    "move": _move_action,
    "switch": _switch_action,
    "mode": _mode_action,
    "attach": _attach_action,
    "release": _attach_action,
}


def _posture(raw: Any, where: str) -> dict[str, float]:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where} must be a table of joint angles")
    return {
        str(k): number(v, f"{where}.{k}", -math.pi, math.pi) for k, v in raw.items()
    }
