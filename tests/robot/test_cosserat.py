"""Cosserat statics against independent solutions: the ODE, the elastica, beam theory."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_bvp

from tdcr_mdn.robot import TendonRobot
from tests.helpers.robot_configs import AREA, EA, EI, INERTIA, NU, E, L, robot_cfg, straight_robot
from tests.oracles.shooting import Shooter

GA = E / (2 * (1 + NU)) * AREA
HORIZONTAL = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # base z along world x

TENSIONS = torch.tensor(
    [[5.0, 0.0, 0.0, 3.0], [0.0, 2.0, 8.0, 10.0], [1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 20.0]],
    dtype=torch.float64,
)


def test_global_equilibrium_equals_the_ode():
    """No load: the local (cut) equations reproduce Rucker & Webster's ODE solution.

    The base strains follow from the local equations at s = 0; from there the ODE is an
    initial-value problem, integrated by RK4 with 144 steps (its error: ~5e-8 m). The
    relaxation's tip converges to it at fourth order in the node spacing.
    """
    tau = TENSIONS[[1, 3]]
    coarse = TendonRobot.from_config(robot_cfg(gravity=None, n_nodes=10))
    shooter = Shooter(coarse, steps_per_segment=16)
    B = tau.shape[0]
    xi0 = shooter._local_solve(shooter.xi_ref.expand(B, 6).clone(), 0.0, tau, torch.zeros(B, 6))
    p, R, _, lengths, tip_residual = shooter.integrate(xi0, tau)
    assert float(tip_residual.abs().max()) < 1e-5  # the tip conditions hold
    errors = []
    for n_nodes in (19, 37, 73):
        robot = TendonRobot.from_config(robot_cfg(gravity=None, n_nodes=n_nodes))
        sol = robot.solve_tensions(tau)
        errors.append(float((p[:, -1] - sol.positions[:, -1]).norm(dim=-1).max()))
        assert float((lengths - sol.tendon_lengths).abs().max()) < 10 * errors[-1]
    assert errors[0] < 2e-5
    assert errors[0] > 8 * errors[1]
    assert errors[2] < 1.5e-7
    assert float((R[:, -1] - sol.rotations[:, -1]).abs().max()) < 1e-6


@pytest.mark.parametrize("rotation", [None, HORIZONTAL])
def test_gravity_relaxation_matches_shooting(rotation):
    """With gravity (backbone weight and disks): relaxation vs shooting on the ODE."""
    overrides = {"n_nodes": 37}
    if rotation is not None:
        overrides["base.rotation"] = rotation
    robot = TendonRobot.from_config(robot_cfg(**overrides))
    tau = TENSIONS[[1]] if rotation is None else TENSIONS[[0]]
    sol = robot.solve_tensions(tau)
    assert bool(sol.converged.all())
    coarse = TendonRobot.from_config(robot_cfg(**{**overrides, "n_nodes": 10}))
    # warm start: the relaxation's strains extrapolated to s = 0 (Newton still has to
    # satisfy the shooting problem's own boundary conditions)
    g = sol.strain_arc_length
    xi0 = sol.strains[:, 0] - (sol.strains[:, 1] - sol.strains[:, 0]) * g[0] / (g[1] - g[0])
    p, _R, _, _, lengths, res = Shooter(coarse, steps_per_segment=8).solve("tension", tau, xi0=xi0)
    assert float(res.max()) < 1e-9
    idx = torch.arange(0, 37, 4)  # the coarse robot's nodes (the disks)
    # RK4 with 8 steps per disk interval is accurate to ~1e-6 m here
    assert float((p - sol.positions[:, idx]).norm(dim=-1).max()) < 3e-6
    assert float((lengths - sol.tendon_lengths).abs().max()) < 3e-7
    # and gravity matters at this scale
    weightless = TendonRobot.from_config(robot_cfg(**{**overrides, "gravity": None}))
    sag = (weightless.solve_tensions(tau).positions[:, -1] - sol.positions[:, -1]).norm(dim=-1)
    assert float(sag.min()) > 1e-4


def elastica_tip(force: float) -> np.ndarray:
    """Planar Cosserat (shearable, extensible) cantilever under a dead force along +x.

    Unknowns x, z, theta (tangent angle from z) and kappa = theta'; the moment balance
    EI kappa' = -F z' with kappa(L) = 0; strains v1 = F cos(theta)/GA, v3 = 1 + F sin/EA.
    """

    def rhs(s, y):
        _x, _z, th, k = y
        v1 = force * np.cos(th) / GA
        v3 = 1.0 + force * np.sin(th) / EA
        dx = v1 * np.cos(th) + v3 * np.sin(th)
        dz = -v1 * np.sin(th) + v3 * np.cos(th)
        return np.vstack((dx, dz, k, -force * dz / EI))

    def bc(y0, y1):
        return np.array([y0[0], y0[1], y0[2], y1[3]])

    s = np.linspace(0.0, L, 401)
    guess = np.zeros((4, s.size))
    guess[1] = s
    out = solve_bvp(rhs, bc, s, guess, tol=1e-10, max_nodes=200000)
    assert out.success, out.message
    return out.sol(L)[:2]


@pytest.mark.parametrize("n_nodes", [19, 37])
@pytest.mark.parametrize("load", [0.5, 2.0, 5.0])
def test_cantilever_matches_elastica(n_nodes, load):
    """Dead transverse tip force F with F L^2 / EI = load (large deflection)."""
    force = load * EI / L**2
    robot = straight_robot(n_nodes=n_nodes)
    sol = robot.solve_tensions(torch.zeros(1, 1), tip_force=torch.tensor([[force, 0.0, 0.0]]))
    assert bool(sol.converged.all())
    x, z = elastica_tip(force)
    tip = sol.positions[0, -1].numpy()
    tol = {19: 2e-5, 37: 2e-6}[n_nodes] * load
    assert abs(tip[0] - x) < tol
    assert abs(tip[2] - z) < tol
    assert abs(tip[1]) < 1e-14


def test_cantilever_small_deflection_limit():
    """Small loads: tip deflection F L^3/(3 EI) (+ shear F L/(GA))."""
    robot = straight_robot(n_nodes=19)
    for force in (1e-4, 1e-3):
        f = torch.tensor([[0.0, force, 0.0]])
        sol = robot.solve_tensions(torch.zeros(1, 1), tip_force=f)
        deflection = sol.positions[0, -1, 1].item()
        beam = force * L**3 / (3 * EI) + force * L / GA
        assert deflection == pytest.approx(beam, rel=1e-4)
        assert deflection == pytest.approx(elastica_tip(force)[0], rel=1e-7)


@pytest.mark.parametrize("n_nodes", [10, 19, 37])
def test_gravity_sag_of_horizontal_backbone(n_nodes):
    """Horizontal cantilever under its own weight q and the disks' point loads P_k:
    w = q L^4/(8 EI) + q L^2/(2 GA) + sum_k P_k a_k^2 (3 L - a_k)/(6 EI) + P_k a_k/(GA)."""
    density, disk_mass = 11.0, 7e-6  # a light robot keeps the sag small (w/L ~ 1e-3)
    robot = TendonRobot.from_config(
        robot_cfg(
            **{
                "n_nodes": n_nodes,
                "base.rotation": HORIZONTAL,
                "density": density,
                "disks.mass": disk_mass,
            }
        )
    )
    sol = robot.solve_tensions(torch.zeros(1, 4))
    assert bool(sol.converged.all())
    g = 9.81
    q = density * AREA * g
    a = robot.disk_arc_lengths.numpy()
    P = disk_mass * g
    beam = q * L**4 / (8 * EI) + q * L**2 / (2 * GA)
    beam += np.sum(P * a**2 * (3 * L - a) / (6 * EI) + P * a / GA)
    # gravity is along base +x for this base rotation
    sag = sol.positions[0, -1, 0].item()
    assert 1e-4 < sag < 5e-4
    assert sag == pytest.approx(beam, rel=2e-4)
    # backbone weight alone (no disks): the uniform-load formula
    no_disks = TendonRobot.from_config(
        robot_cfg(
            **{
                "n_nodes": n_nodes,
                "base.rotation": HORIZONTAL,
                "density": density,
                "disks.mass": 0.0,
            }
        )
    )
    sag0 = no_disks.solve_tensions(torch.zeros(1, 4)).positions[0, -1, 0].item()
    uniform = q * L**4 / (8 * EI) + q * L**2 / (2 * GA)
    assert sag0 == pytest.approx(uniform, rel=2e-4)


def test_moment_of_inertia_constants():
    assert INERTIA == pytest.approx(math.pi * 0.003**4 / 4)
    assert EI == pytest.approx(91e6 * INERTIA)
