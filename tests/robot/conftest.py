"""Robots shared by the robot tests."""

from __future__ import annotations

import pytest
from robot_helpers import robot_cfg

from tdcr_mdn.robot import TendonRobot


@pytest.fixture(scope="session")
def reference_robot() -> TendonRobot:
    """The configured reference robot (gravity on)."""
    return TendonRobot.from_config(robot_cfg())


@pytest.fixture(scope="session")
def weightless_robot() -> TendonRobot:
    """The reference robot without gravity."""
    return TendonRobot.from_config(robot_cfg(gravity=None))
