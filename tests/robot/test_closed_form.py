"""A single straight tendon without gravity: the exact Cosserat solution is an arc.

With one straight tendon at offset ``delta`` the tendon tangent stays on the body z axis, so
the local equilibrium gives constant strains ``v = (0, 0, 1 - tau/(EA))`` and
``u = (0, tau delta/(EI), 0)`` (curvature per unit *reference* arc length). The backbone is
then a circular arc of bending angle ``theta = u L`` and radius ``|v| / u``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.helpers.robot_configs import EA, EI, OFFSET, L, straight_robot


def arc_tip(tau: float, angle: float) -> np.ndarray:
    kappa = tau * OFFSET / EI
    stretch = 1.0 - tau / EA
    theta = kappa * L
    radius = stretch / kappa
    inplane = radius * (1.0 - math.cos(theta))
    return np.array(
        [inplane * math.cos(angle), inplane * math.sin(angle), radius * math.sin(theta)]
    )


@pytest.mark.parametrize("n_nodes", [2, 5, 19, 46])
@pytest.mark.parametrize("angle", [0.0, 2.0 * math.pi / 3.0, -1.1])
def test_single_tendon_is_exact_arc(n_nodes, angle):
    robot = straight_robot(n_nodes=n_nodes, angles=(angle,), tension_limit=100.0)
    tensions = torch.tensor([[0.5], [5.0], [20.0], [60.0]], dtype=torch.float64)
    sol = robot.solve_tensions(tensions)
    assert bool(sol.converged.all())
    for b, tau in enumerate(tensions[:, 0].tolist()):
        tip = sol.positions[b, -1].numpy()
        np.testing.assert_allclose(tip, arc_tip(tau, angle), rtol=0, atol=1e-9)
        kappa = tau * OFFSET / EI
        # every node on the arc: constant strains
        u = sol.strains[b, :, 3:].numpy()
        v = sol.strains[b, :, :3].numpy()
        bend = kappa * np.array([-math.sin(angle), math.cos(angle), 0.0])
        np.testing.assert_allclose(u, np.broadcast_to(bend, u.shape), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(v[:, 2], 1.0 - tau / EA, rtol=0, atol=1e-13)
        np.testing.assert_allclose(v[:, :2], 0.0, atol=1e-13)
        # tendon length: (|v| - u delta) L
        assert sol.tendon_lengths[b, 0].item() == pytest.approx(
            (1.0 - tau / EA - kappa * OFFSET) * L, abs=1e-13
        )


def test_node_positions_lie_on_the_arc():
    robot = straight_robot(n_nodes=11, angles=(0.0,))
    tau = 12.0
    sol = robot.solve_tensions(torch.tensor([[tau]]))
    kappa = tau * OFFSET / EI
    radius = (1.0 - tau / EA) / kappa
    s = sol.arc_length.numpy()
    expected = np.stack(
        [radius * (1 - np.cos(kappa * s)), np.zeros_like(s), radius * np.sin(kappa * s)], -1
    )
    np.testing.assert_allclose(sol.positions[0].numpy(), expected, atol=1e-12)
    # body z axis is the arc's tangent
    tangent = np.stack([np.sin(kappa * s), np.zeros_like(s), np.cos(kappa * s)], -1)
    np.testing.assert_allclose(sol.rotations[0, :, :, 2].numpy(), tangent, atol=1e-12)
    assert sol.residual.item() < 1e-12
