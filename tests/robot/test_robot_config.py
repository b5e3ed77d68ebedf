"""models/talos.toml as the lab reads it: validation, names by kind, and a module
that needs neither MuJoCo nor Pinocchio."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from server.core.errors import ModelError
from server.robot.config import ROBOT_CONFIG_PATH, ROBOT_KEYS, load_robot_config


def test_end_effector_names_by_kind() -> None:
    config = load_robot_config()
    assert config.end_effector_names("foot") == ("left_foot", "right_foot")
    assert config.end_effector_names("hand") == ("left_hand", "right_hand")
    assert config.end_effector_names() == tuple(e.name for e in config.end_effectors)
    with pytest.raises(ModelError, match="kind 'knee' unknown; valid: foot, hand"):
        config.end_effector_names("knee")  # type: ignore[arg-type]


def test_every_robot_key_is_required(tmp_path: Path) -> None:
    source = ROBOT_CONFIG_PATH.read_text()
    for key in sorted(ROBOT_KEYS):
        lines = [ln for ln in source.splitlines() if not ln.startswith(f"{key} =")]
        path = tmp_path / f"no_{key}.toml"
        path.write_text("\n".join(lines))
        with pytest.raises(ModelError, match=f"Missing key.*{key}"):
            load_robot_config(path)
    path = tmp_path / "extra.toml"
    path.write_text(source.replace("[robot]\n", '[robot]\nhip_link = "base_link"\n'))
    with pytest.raises(ModelError, match="Unknown key.*hip_link"):
        load_robot_config(path)


def test_the_configuration_imports_no_simulator() -> None:
    """The web parent reads the configuration without mapping MuJoCo or Pinocchio."""
    code = (
        "import sys\n"
        "import server.robot.config as c\n"
        "c.load_robot_config()\n"
        "heavy = [m for m in ('mujoco', 'pinocchio', 'piqp') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    root = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root)
