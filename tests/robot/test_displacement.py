"""Displacement control: round trips, slack tendons, symmetry, warm starts."""

from __future__ import annotations

import math

import pytest
import torch

from tdcr_mdn.robot import TendonRobot
from tests.helpers.robot_configs import robot_cfg

TENSIONS = torch.tensor(
    [[5.0, 0.0, 0.0, 3.0], [0.0, 2.0, 8.0, 10.0], [12.0, 3.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]],
    dtype=torch.float64,
)


@pytest.mark.parametrize("gravity", [None, [0.0, 0.0, -9.81], [-9.81, 0.0, 0.0]])
@pytest.mark.parametrize("n_nodes", [10, 19])
def test_round_trip_tensions_shape_displacements(gravity, n_nodes):
    """tensions -> shape -> displacements -> solve_displacements -> same tensions and shape."""
    robot = TendonRobot.from_config(robot_cfg(gravity=gravity, n_nodes=n_nodes))
    forward = robot.solve_tensions(TENSIONS)
    assert bool(forward.converged.all())
    d = forward.displacements  # an idle tendon's "just taut" value may lie below -10 mm
    back = robot.solve_displacements(d, check_limits=False)
    assert bool(back.converged.all())
    assert float(back.residual.max()) < robot.solver.tolerance
    assert torch.allclose(back.tensions, TENSIONS, rtol=0, atol=1e-6)
    assert float((back.positions - forward.positions).abs().max()) < 1e-10
    assert float((back.rotations - forward.rotations).abs().max()) < 1e-9
    assert torch.allclose(back.displacements, d, rtol=0, atol=robot.solver.tolerance * robot.length)


@pytest.mark.parametrize("gravity", [None, [0.0, 0.0, -9.81]])
def test_slack_tendon_carries_exactly_zero_tension(gravity):
    robot = TendonRobot.from_config(robot_cfg(gravity=gravity))
    # 0: tendon 0 pulled, the others released by more than the bend lengthens their paths;
    # 1: the three straight tendons taut (their net pull compresses the backbone), the
    # helix's path is shorter than its free length
    d = torch.tensor([[0.01, -0.008, -0.008, -0.008], [0.02, -0.005, 0.0, 0.0]])
    sol = robot.solve_displacements(d)
    assert bool(sol.converged.all())
    tau = sol.tensions
    slack = tau == 0.0
    assert slack.tolist() == [[False, True, True, True], [False, False, False, True]]
    assert float(tau[~slack].min()) > 1.0
    assert bool((tau >= 0.0).all())
    # complementarity: taut tendons have exactly their free length, slack ones more
    gap = sol.displacements - d  # >= 0: the path is shorter than the free tendon
    assert float(gap[~slack].abs().max()) < 1e-12
    assert float(gap[slack].min()) > 0.0
    # the slack tendon changes nothing: the same tensions as tension input give this shape
    again = robot.solve_tensions(tau)
    assert float((again.positions - sol.positions).abs().max()) < 1e-10


def test_all_tendons_released_gives_the_unloaded_shape(reference_robot):
    d = torch.full((1, 4), -0.005, dtype=torch.float64)
    sol = reference_robot.solve_displacements(d)
    assert bool(sol.converged.all())
    assert torch.equal(sol.tensions, torch.zeros(1, 4, dtype=torch.float64))
    free = reference_robot.solve_tensions(torch.zeros(1, 4))
    assert float((free.positions - sol.positions).abs().max()) < 1e-12


def rotation_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


@pytest.mark.parametrize("gravity", [None, [0.0, 0.0, -9.81]])
def test_rotating_the_tendons_rotates_the_shape(gravity):
    """All tendon angles + 120 deg (helix included): the shape turns 120 deg about base z.

    Gravity along the base axis keeps the symmetry.
    """
    cfg = robot_cfg(gravity=gravity)
    robot = TendonRobot.from_config(cfg)
    for tendon in cfg.tendons:
        tendon.angle_deg = tendon.angle_deg + 120.0
    turned = TendonRobot.from_config(cfg)
    Rz = rotation_z(2.0 * math.pi / 3.0)
    a = robot.solve_tensions(TENSIONS)
    b = turned.solve_tensions(TENSIONS)
    assert float((b.positions - a.positions @ Rz.T).abs().max()) < 1e-12
    assert float((b.rotations - Rz @ a.rotations @ Rz.T).abs().max()) < 1e-11
    d = torch.tensor([[0.02, 0.0, -0.005, 0.01]], dtype=torch.float64)
    a = robot.solve_displacements(d)
    b = turned.solve_displacements(d)
    assert torch.allclose(a.tensions, b.tensions, rtol=0, atol=1e-8)
    assert float((b.positions - a.positions @ Rz.T).abs().max()) < 1e-11
    # and a genuinely different shape: the robot's tendons are not symmetric by 120 deg
    assert float((a.positions - b.positions).abs().max()) > 1e-3


def test_warm_start_converges_to_the_same_shape(reference_robot):
    lo, hi = reference_robot.displacement_limits
    g = torch.Generator().manual_seed(3)
    d = lo + (hi - lo) * torch.rand(16, 4, generator=g, dtype=torch.float64)
    cold = reference_robot.solve_displacements(d)
    nearby = reference_robot.solve_displacements((d + 1e-4).clamp(lo, hi))
    warm = reference_robot.solve_displacements(d, init=nearby)
    assert bool(cold.converged.all()) and bool(warm.converged.all())
    assert float((warm.positions - cold.positions).abs().max()) < 1e-9
    assert torch.allclose(warm.tensions, cold.tensions, rtol=0, atol=1e-6)


def test_random_displacements_converge_and_flag_limits(reference_robot):
    """Every configuration of a random batch converges; within_limits follows the tensions."""
    lo, hi = reference_robot.displacement_limits
    g = torch.Generator().manual_seed(0)
    d = lo + (hi - lo) * torch.rand(300, 4, generator=g, dtype=torch.float64)
    sol = reference_robot.solve_displacements(d)
    assert bool(sol.converged.all())
    assert bool(torch.isfinite(sol.positions).all())
    assert torch.equal(sol.within_limits, (sol.tensions <= reference_robot.tension_limit).all(-1))
    assert 0.3 < sol.within_limits.double().mean().item() < 1.0


def test_unconverged_shapes_are_nan(weightless_robot):
    cfg = robot_cfg(gravity=None, **{"solver.max_iterations": 1})
    robot = TendonRobot.from_config(cfg)
    sol = robot.solve_displacements(torch.tensor([[0.03, 0.0, 0.0, 0.02]]))
    assert not bool(sol.converged[0])
    assert bool(torch.isnan(sol.positions).all()) and bool(torch.isnan(sol.rotations).all())
    assert float(sol.residual[0]) > robot.solver.tolerance
    assert bool(torch.isfinite(sol.tensions).all())
