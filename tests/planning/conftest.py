"""Shared fixtures for the planning tests."""

from pathlib import Path

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO.parent / "shared" / "data"


def _env_from_config(name: str, **overrides):
    """Instantiate conf/env/<name>.yaml with paths.root_dir at the repository root."""
    cfg = OmegaConf.create({"paths": {"root_dir": str(REPO)}})
    cfg.env = OmegaConf.load(REPO / "conf" / "env" / f"{name}.yaml")
    for key, value in overrides.items():
        cfg.env[key] = value
    return instantiate(cfg.env)


def _require_shared_mesh(file_name: str) -> Path:
    path = SHARED_DATA / file_name
    if not path.is_file():
        pytest.skip(f"real chest mesh not available: {path} is absent (../shared/data)")
    return path


@pytest.fixture(scope="session")
def env_from_config():
    """Instantiate conf/env/<name>.yaml (with overrides)."""
    return _env_from_config


@pytest.fixture(scope="session")
def require_shared_mesh():
    """Path of a file in ../shared/data, or skip the test with the reason."""
    return _require_shared_mesh


@pytest.fixture(scope="session")
def cavity_env():
    return _env_from_config("cavity")
