"""Tube densities around predicted bodies: normalised, and their radius is recovered."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.evaluation import (
    fit_tube_sigma,
    hdr_coverage,
    point_at_arc_length,
    point_nll,
    resample_polyline,
    tube_log_prob,
    tube_mixture,
)


def _arc(length=0.1, radius=0.12, n=31, plane_angle=0.0):
    phi = np.linspace(0.0, length / radius, n)
    r = radius * (1 - np.cos(phi))
    return np.stack([r * np.cos(plane_angle), r * np.sin(plane_angle), radius * np.sin(phi)], -1)


def _tube_points(backbone, sigma, n, rng):
    """Independent of tube_mixture: uniform arc length on the polyline plus isotropic noise."""
    length = np.linalg.norm(np.diff(backbone, axis=0), axis=1).sum()
    return point_at_arc_length(backbone, rng.uniform(0, length, n)) + rng.normal(
        scale=sigma, size=(n, 3)
    )


def test_tube_density_integrates_to_one():
    sigma = 3e-3
    backbone = _arc()
    gmm = tube_mixture(backbone[None], sigma)
    # importance sampling from a uniform box 6 sigma around the body (holds all but ~1e-8)
    lo, hi = backbone.min(0) - 6 * sigma, backbone.max(0) + 6 * sigma
    rng = np.random.default_rng(0)
    n = 200_000
    u = rng.uniform(lo, hi, size=(n, 3))
    volume = float(np.prod(hi - lo))
    dens = np.exp(-point_nll(gmm, u[None])[0])
    estimate = volume * dens.mean()
    standard_error = volume * dens.std() / np.sqrt(n)
    assert standard_error < 0.02
    assert estimate == pytest.approx(1.0, abs=4 * standard_error)


def test_tube_mixture_structure():
    backbones = np.stack([_arc(), _arc(plane_angle=1.0)])
    gmm = tube_mixture(backbones, 2e-3, node_spacing=1e-3)
    assert gmm.batch_size == 2 and gmm.n_components == 101  # 0.1 m at 1 mm
    np.testing.assert_allclose(gmm.weights.numpy(), 1.0 / 101)
    np.testing.assert_allclose(
        gmm.covariances().numpy(), np.broadcast_to(4e-6 * np.eye(3), (2, 101, 3, 3))
    )
    np.testing.assert_allclose(gmm.means[:, 0].numpy(), backbones[:, 0], atol=1e-12)
    np.testing.assert_allclose(gmm.means[:, -1].numpy(), backbones[:, -1], atol=1e-12)
    spacing = np.linalg.norm(np.diff(gmm.means[0].numpy(), axis=0), axis=1)
    np.testing.assert_allclose(spacing, spacing.mean(), rtol=1e-3)  # equal arc length
    x = np.random.default_rng(1).normal(scale=0.01, size=(50, 3)) + backbones[1].mean(0)
    np.testing.assert_allclose(
        tube_log_prob(gmm.means[1].numpy(), x, 2e-3), -point_nll(gmm[1], x[None])[0], rtol=1e-10
    )


def test_fitted_radius_is_recovered():
    rng = np.random.default_rng(2)
    sigma = 2.5e-3
    backbones = np.stack([_arc(radius=r, plane_angle=a) for r, a in [(0.1, 0), (0.2, 1), (1, 2)]])
    clouds = [_tube_points(b, sigma, 1500, rng) for b in backbones]
    fit = fit_tube_sigma(backbones, clouds, max_points_per_configuration=1000, seed=3)
    assert fit.sigma == pytest.approx(sigma, rel=0.03)
    assert fit.n_points == 3000
    nll_all = np.concatenate(point_nll(tube_mixture(backbones, fit.sigma), clouds))
    assert fit.nll == pytest.approx(nll_all.mean(), abs=0.05)  # 1000 of 1500 points fitted
    whole = fit_tube_sigma(backbones, clouds, max_points_per_configuration=1500)
    exact = np.concatenate(point_nll(tube_mixture(backbones, whole.sigma), clouds)).mean()
    assert whole.nll == pytest.approx(exact, abs=1e-8)  # nearest-node truncation is exact
    # the fitted tube is calibrated on fresh data from the same process
    test = [_tube_points(b, sigma, 1500, rng) for b in backbones]
    levels = np.array([0.25, 0.5, 0.75])
    cov = hdr_coverage(tube_mixture(backbones, fit.sigma), test, levels, n_samples=4000, seed=4)
    np.testing.assert_allclose(cov, levels, atol=0.03)


def test_wide_tube_fit_uses_enough_nodes():
    # sigma = 15 mm spans more than the first 48 nodes at 1 mm: the fit must widen its set
    rng = np.random.default_rng(5)
    backbones = np.stack([_arc(length=0.2, radius=0.3)])
    clouds = [_tube_points(backbones[0], 15e-3, 1500, rng)]
    fit = fit_tube_sigma(backbones, clouds, max_points_per_configuration=1500)
    exact = point_nll(tube_mixture(backbones, fit.sigma), clouds)[0].mean()
    assert fit.nll == pytest.approx(exact, abs=1e-8)
    assert fit.sigma == pytest.approx(15e-3, rel=0.05)


def test_resample_polyline_keeps_ends_and_spacing():
    line = np.array([[0.0, 0, 0], [0, 0, 0.03], [0.01, 0, 0.03]])
    out = resample_polyline(line, 5)
    np.testing.assert_allclose(
        out, [[0, 0, 0], [0, 0, 0.01], [0, 0, 0.02], [0, 0, 0.03], [0.01, 0, 0.03]], atol=1e-15
    )
    assert resample_polyline(line[None], 5).shape == (1, 5, 3)


def test_tube_bad_input():
    backbone = _arc()[None]
    with pytest.raises(ValueError, match="sigma"):
        tube_mixture(backbone, -1.0)
    with pytest.raises(ValueError, match="node_spacing"):
        tube_mixture(backbone, 1e-4, node_spacing=1e-3)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="search bound"):
        fit_tube_sigma(backbone, [_tube_points(backbone[0], 0.2, 200, rng)])
    with pytest.raises(ValueError, match="configurations"):
        fit_tube_sigma(np.concatenate([backbone] * 2), [np.zeros((10, 3))])
    with pytest.raises(ValueError, match="polylines"):
        resample_polyline(np.zeros((4, 2)), 3)
