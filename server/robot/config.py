"""What ``models/talos.toml`` says about the robot, and the scene objects.

Pure configuration: reading this module imports neither MuJoCo nor Pinocchio, so
processes that only need names and sizes (the web parent, the scenario loader) can
use it without mapping the simulator. The models themselves are built in
:mod:`server.robot.model_loading`, which re-exports everything here.

Public API: :func:`load_robot_config` → :class:`RobotConfig` (with
:class:`EndEffectorConfig` and :class:`VariantConfig`), :class:`SceneObject`,
:func:`weld_name`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Literal

import numpy as np
import tomllib

from server.core.errors import ModelError
from server.core.paths import MODELS_DIR

ROBOT_CONFIG_PATH = MODELS_DIR / "talos.toml"

EndEffectorKind = Literal["foot", "hand"]
END_EFFECTOR_KINDS: tuple[EndEffectorKind, ...] = ("foot", "hand")

ROBOT_KEYS = frozenset(
    {
        "package_dir",
        "urdf",
        "srdf",
        "start_pose",
        "base_link",
        "torso_link",
        "joint_friction",
    }
)
"""The keys of the ``[robot]`` table, all required."""
END_EFFECTOR_KEYS = frozenset({"link", "offset", "half_extents", "kind"})
VARIANT_KEYS = frozenset({"label", "effort_overrides"})


@dataclass(frozen=True)
class EndEffectorConfig:
    """One end-effector frame (paper §II-A) attached to a robot link."""

    name: str
    """Alias used everywhere in the lab, e.g. ``left_foot``."""
    link: str
    """URDF link the frame is rigidly attached to."""
    offset: tuple[float, float, float]
    """Frame origin in the link frame [m]; the frame has the link's orientation."""
    half_extents: tuple[float, float]
    """Contact rectangle half-length (x) and half-width (y) [m]; zero for a point."""
    kind: EndEffectorKind
    """``foot`` (balances with a sole, has force/torque sensors) or ``hand``."""


@dataclass(frozen=True)
class VariantConfig:
    """A named model variant; only ``talos`` is the real robot."""

    name: str
    label: str
    effort_overrides: dict[str, float] = field(default_factory=dict)
    """Joint name -> effort limit [N·m] replacing the URDF's."""


@dataclass(frozen=True)
class RobotConfig:
    """Everything ``models/talos.toml`` says about the robot."""

    package_dir: str
    """Folder of the robot in the ``example-robot-data`` package's ``robots/``."""
    urdf: str
    """URDF path inside ``package_dir``."""
    srdf: str
    """SRDF path inside ``package_dir`` (its group states are named poses)."""
    start_pose: str
    """SRDF group state the robot starts in."""
    base_link: str
    torso_link: str
    """The link external forces call ``torso``."""
    """The link that gets the free joint; its orientation is the hip's (frame C)."""
    joint_friction: bool
    """Keep the URDF's Coulomb joint friction in the simulation."""
    end_effectors: tuple[EndEffectorConfig, ...]
    variants: dict[str, VariantConfig]

    def end_effector(self, name: str) -> EndEffectorConfig:
        for ee in self.end_effectors:
            if ee.name == name:
                return ee
        valid = ", ".join(ee.name for ee in self.end_effectors)
        raise ModelError(f"End-effector '{name}' not found; available: {valid}")

    def end_effector_names(
        self, kind: EndEffectorKind | None = None
    ) -> tuple[str, ...]:
        """Names of the end-effectors (of one ``kind`` if given), in file order."""
        if kind is not None and kind not in END_EFFECTOR_KINDS:
            raise ModelError(
                f"End-effector kind '{kind}' unknown; valid: "
                f"{', '.join(END_EFFECTOR_KINDS)}"
            )
        return tuple(
            ee.name for ee in self.end_effectors if kind is None or ee.kind == kind
        )

    def variant(self, name: str) -> VariantConfig:
        if name not in self.variants:
            valid = ", ".join(self.variants)
            raise ModelError(f"Model variant '{name}' not found; available: {valid}")
        return self.variants[name]


def _check_keys(table: dict, allowed: set[str] | frozenset[str], where: str) -> None:
    unknown = set(table) - allowed
    if unknown:
        raise ModelError(
            f"Unknown key(s) {sorted(unknown)} in {where}; allowed: {sorted(allowed)}"
        )


def _vector(value: object, size: int, where: str) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise ModelError(f"{where} must be {size} finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)


def _end_effector(name: str, table: dict, where: str) -> EndEffectorConfig:
    _check_keys(table, END_EFFECTOR_KEYS, where)
    if table.get("kind") not in END_EFFECTOR_KINDS:
        raise ModelError(f"{where}.kind must be 'foot' or 'hand'")
    half = _vector(table.get("half_extents", (0.0, 0.0)), 2, f"{where}.half_extents")
    if min(half) < 0.0:
        raise ModelError(f"{where}.half_extents must be >= 0, got {half}")
    return EndEffectorConfig(
        name=name,
        link=str(table["link"]),
        offset=_vector(table.get("offset", (0, 0, 0)), 3, f"{where}.offset"),  # type: ignore[arg-type]
        half_extents=half,  # type: ignore[arg-type]
        kind=table["kind"],
    )


def _variant(name: str, table: dict, where: str) -> VariantConfig:
    _check_keys(table, VARIANT_KEYS, where)
    overrides = {str(k): float(v) for k, v in table.get("effort_overrides", {}).items()}
    if any(not np.isfinite(v) or v <= 0 for v in overrides.values()):
        raise ModelError(f"{where}.effort_overrides must be positive numbers")
    return VariantConfig(name, str(table.get("label", name)), overrides)


@cache
def load_robot_config(path: Path = ROBOT_CONFIG_PATH) -> RobotConfig:
    """Read and validate ``models/talos.toml`` (unknown or missing keys are errors)."""
    raw = tomllib.loads(Path(path).read_text())
    _check_keys(raw, {"robot", "end_effectors", "variants"}, str(path))
    robot = raw["robot"]
    _check_keys(robot, ROBOT_KEYS, f"{path} [robot]")
    missing = ROBOT_KEYS - set(robot)
    if missing:
        raise ModelError(f"Missing key(s) {sorted(missing)} in {path} [robot]")
    ees = tuple(
        _end_effector(name, table, f"{path} [end_effectors.{name}]")
        for name, table in raw.get("end_effectors", {}).items()
    )
    variants = {
        name: _variant(name, table, f"{path} [variants.{name}]")
        for name, table in raw.get("variants", {}).items()
    }
    if "talos" not in variants:
        raise ModelError(f"{path} must define the stock variant [variants.talos]")
    return RobotConfig(end_effectors=ees, variants=variants, **robot)


@dataclass(frozen=True)
class SceneObject:
    """A free rigid box added to the scene (tables, boxes, walls when ``fixed``)."""

    name: str
    size: tuple[float, float, float]
    """Full lengths along x, y, z [m]."""
    position: tuple[float, float, float]
    """Centre in the world [m]."""
    mass: float = 1.0
    """[kg]; ignored for fixed objects."""
    friction: float = 0.8
    fixed: bool = False
    rgba: tuple[float, float, float, float] = (0.55, 0.42, 0.3, 1.0)
    floor_friction: float | None = None
    """Friction with the floor, if it differs from ``friction`` (MuJoCo would take
    the larger of the two geoms' values; an explicit contact pair sets it)."""
    attached_to: tuple[str, ...] = ()
    """Welded at the start to ``world`` (held by someone) and/or hand end-effectors
    (carried); scenario events attach and release it (a movable object only)."""
    robot_collision: bool = True
    """Collides with the robot (off for a carried box welded between the hands)."""


def weld_name(obj: str, target: str) -> str:
    """Name of the (inactive at build) weld between a movable object and ``target``
    (``world`` or a hand end-effector); the simulation turns them on and off."""
    return f"{obj}@{target}"
