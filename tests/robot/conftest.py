"""Robots shared by the robot tests."""

from __future__ import annotations

import pytest
import torch

from tdcr_mdn.robot import TendonRobot
from tests.helpers.robot_configs import robot_cfg


@pytest.fixture(scope="session")
def reference_robot() -> TendonRobot:
    """The configured reference robot (gravity on)."""
    return TendonRobot.from_config(robot_cfg())


@pytest.fixture(scope="session")
def weightless_robot() -> TendonRobot:
    """The reference robot without gravity."""
    return TendonRobot.from_config(robot_cfg(gravity=None))


@pytest.fixture(autouse=True)
def _single_thread():
    """Small batches run faster on one thread, above all on a shared machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
