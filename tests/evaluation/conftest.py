"""Random mixtures at the scales of the robot: components millimetres wide, centimetres apart."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from tdcr_mdn.models import GaussianMixture


def _random_mixture(
    batch: int, k: int, seed: int, *, sd_mm: float = 2.0, spread_mm: float = 30.0
) -> GaussianMixture:
    """Batch of K-component mixtures: means spread over ``spread_mm``, anisotropic
    covariances with standard deviations around ``sd_mm`` (all in metres)."""
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.full(k, 3.0), size=batch)
    means = rng.normal(scale=spread_mm * 1e-3, size=(batch, k, 3))
    sd = sd_mm * 1e-3 * rng.uniform(0.5, 1.5, size=(batch, k, 3))
    rot = np.linalg.qr(rng.normal(size=(batch, k, 3, 3)))[0]
    cov = rot @ (sd[..., :, None] ** 2 * np.eye(3)) @ np.swapaxes(rot, -1, -2)
    factors = np.swapaxes(np.linalg.cholesky(np.linalg.inv(cov)), -1, -2)
    return GaussianMixture.from_numpy(weights, means, np.triu(factors))


@pytest.fixture
def random_mixture() -> Callable[..., GaussianMixture]:
    return _random_mixture


def scale_covariances(gmm: GaussianMixture, factor: float) -> GaussianMixture:
    """Same mixture with every covariance multiplied by ``factor``."""
    return GaussianMixture(
        weights=gmm.weights,
        means=gmm.means,
        precision_factors=gmm.precision_factors / factor**0.5,
    )


@pytest.fixture
def scaled() -> Callable[[GaussianMixture, float], GaussianMixture]:
    return scale_covariances


@pytest.fixture
def generator() -> Callable[[int], torch.Generator]:
    return lambda seed: torch.Generator().manual_seed(seed)
