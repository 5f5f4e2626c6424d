"""Tip Jacobian with respect to the tensions (implicit differentiation) vs finite differences."""

from __future__ import annotations

import pytest
import torch

from tdcr_mdn.robot import TendonRobot
from tests.helpers.robot_configs import robot_cfg

TENSIONS = torch.tensor([[5.0, 0.5, 0.2, 3.0], [0.3, 2.0, 8.0, 10.0]], dtype=torch.float64)


def central_differences(robot: TendonRobot, tau: torch.Tensor, step: float) -> torch.Tensor:
    B, T = tau.shape
    shifts = step * torch.eye(T, dtype=torch.float64)
    plus = (tau[:, None, :] + shifts).reshape(-1, T)
    minus = (tau[:, None, :] - shifts).reshape(-1, T)
    p = robot.solve_tensions(plus).positions[:, -1].reshape(B, T, 3)
    m = robot.solve_tensions(minus).positions[:, -1].reshape(B, T, 3)
    return ((p - m) / (2 * step)).transpose(1, 2)  # [B, 3, T]


@pytest.mark.parametrize(
    ("gravity", "n_nodes"), [(None, 10), (None, 19), ([0.0, 0.0, -9.81], 19), ([-9.81, 0, 0], 10)]
)
def test_tip_jacobian_matches_finite_differences(gravity, n_nodes):
    cfg = robot_cfg(gravity=gravity, n_nodes=n_nodes, **{"solver.tolerance": 1e-12})
    robot = TendonRobot.from_config(cfg)
    jac = robot.tip_jacobian(TENSIONS)
    assert jac.shape == (2, 3, 4)
    fd = central_differences(robot, TENSIONS, 1e-4)
    scale = float(jac.abs().max())
    assert scale > 1e-3  # m/N: the tip moves millimetres per newton
    assert float((jac - fd).abs().max()) < 1e-6 * scale
