"""Repository paths the tests read (one place)."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
CONF_DIR = REPO_ROOT / "conf"
NOTEBOOKS = REPO_ROOT / "notebooks"
ROBOT_YAML = CONF_DIR / "robot" / "tdcr_4tendon.yaml"
# the real chest meshes live beside the project, never inside it
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
