"""The constant-curvature baseline against the Cosserat model where it is valid."""

from __future__ import annotations

import math

import pytest
import torch

from tdcr_mdn.robot import TendonRobot
from tests.helpers.robot_configs import EA, EI, OFFSET, L, robot_cfg, straight_robot

ANGLES = (0.0, 2 * math.pi / 3, 4 * math.pi / 3)


def test_single_tendon_arc_closed_form():
    robot = straight_robot(angles=(0.0,))
    d = 0.01
    cc = robot.constant_curvature_solution(torch.tensor([[d]], dtype=torch.float64))
    # d = L (eps + delta k) with tau = EA (-eps) = EI k / delta
    tau = d / (L * (1 / EA + OFFSET**2 / EI))
    assert cc.tensions[0, 0].item() == pytest.approx(tau, rel=1e-12)
    assert cc.curvature[0, 1].item() == pytest.approx(tau * OFFSET / EI, rel=1e-12)
    assert cc.axial_strain[0].item() == pytest.approx(-tau / EA, rel=1e-12)


@pytest.mark.parametrize("n_nodes", [5, 19])
def test_agrees_with_cosserat_for_straight_tendons(n_nodes):
    """Straight tendons, no gravity: the Cosserat strains are constant, so both models give
    the same arc, slack tendons included."""
    robot = straight_robot(n_nodes=n_nodes, angles=ANGLES)
    d = torch.tensor(
        [
            [0.002, 0.0, 0.0],
            [0.01, -0.004, -0.004],
            [0.01, 0.005, -0.01],
            [-0.005, -0.005, -0.005],
            [0.03, -0.01, 0.002],
        ],
        dtype=torch.float64,
    )
    cc = robot.constant_curvature_solution(d)
    sol = robot.solve_displacements(d)
    assert bool(sol.converged.all())
    assert float((cc.positions - sol.positions).abs().max()) < 1e-9
    assert torch.allclose(cc.tensions, sol.tensions, rtol=1e-6, atol=1e-6)
    assert torch.equal(cc.tensions == 0, sol.tensions == 0)


def test_helical_tendon_is_left_out(weightless_robot):
    """The helix is not part of the classical model: its displacement changes nothing."""
    d = torch.tensor([[0.01, 0.0, -0.005, 0.0], [0.01, 0.0, -0.005, 0.03]], dtype=torch.float64)
    cc = weightless_robot.constant_curvature_solution(d)
    assert torch.equal(cc.positions[0], cc.positions[1])
    assert bool((cc.tensions[:, 3] == 0).all())
    # the straight-tendon part is still the Cosserat answer of the same robot without helix
    straight = straight_robot(angles=ANGLES, n_nodes=weightless_robot.n_nodes)
    co = straight.solve_displacements(d[:, :3])
    assert float((co.positions - cc.positions).abs().max()) < 1e-9


def test_constant_curvature_validates_inputs(weightless_robot):
    with pytest.raises(ValueError, match=r"displacements\[0, 2\]=0\.5 m: outside"):
        weightless_robot.constant_curvature([[0.0, 0.0, 0.5, 0.0]])
    positions = weightless_robot.constant_curvature(torch.zeros(2, 4))
    assert positions.shape == (2, weightless_robot.n_nodes, 3)
    assert torch.allclose(positions[..., 2], weightless_robot.arc_length.expand(2, -1))


def test_reference_robot_cc_uses_nodes(reference_robot):
    cc = TendonRobot.from_config(robot_cfg()).constant_curvature(torch.zeros(1, 4))
    assert cc.shape == (1, reference_robot.n_nodes, 3)
