"""Shared fixtures for the planning tests."""

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning.cavity import make_obstacle
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.threads import compute_threads
from tests.helpers.paths import REPO_ROOT as REPO
from tests.helpers.paths import SHARED_DATA
from tests.helpers.robot_configs import robot_cfg


def _env_from_config(name: str, **overrides):
    """Instantiate conf/env/<name>.yaml with paths.root_dir at the repository root."""
    cfg = OmegaConf.create({"paths": {"root_dir": str(REPO)}, "robot": {"length": 0.2}})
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


def _point_predictor(d: np.ndarray) -> GaussianMixture:
    """A toy "robot": one component whose mean moves with 2 displacements (metres)."""
    d = np.atleast_2d(d)
    means = np.column_stack([0.2 * (d[:, 0] - 0.5), 0.2 * (d[:, 1] - 0.5), np.full(len(d), 0.05)])
    b = len(d)
    return GaussianMixture(
        weights=torch.ones(b, 1, dtype=torch.float64),
        means=torch.from_numpy(means[:, None]),
        precision_factors=torch.eye(3, dtype=torch.float64).expand(b, 1, 3, 3) * 500.0,
    )


@pytest.fixture(scope="session")
def point_predictor():
    """Predictor d [B, 2] -> one-component GaussianMixture whose mean follows d."""
    return _point_predictor


@pytest.fixture(scope="module")
def one_thread() -> Iterator[None]:
    """Batched rod solves on one thread, as the command lines run them (on a busy machine
    two torch threads spin-wait on each other); a module asks for it with
    ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    with compute_threads(1):
        yield


@pytest.fixture(scope="module")
def robot() -> TendonRobot:
    """The reference robot (``conf/robot/tdcr_4tendon.yaml``); a module may define its own."""
    return TendonRobot.from_config(robot_cfg())


@pytest.fixture(scope="module")
def obstacle_env():
    """The closed sphere beside the robot, on +x (``make_obstacle``, free space outside)."""
    return make_obstacle(azimuth_deg=0.0)
