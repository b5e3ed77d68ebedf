"""Where the repository's data folders are (models/, scenarios/, web/)."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
MODELS_DIR = REPO_ROOT / "models"
SCENARIO_DIR = REPO_ROOT / "scenarios"
WEB_DIR = REPO_ROOT / "web"
