"""GaussianMixture against torch.distributions, Monte-Carlo moments and extreme inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.models.mixture import upper_triangular_from_raw


def random_mixture(
    b: int, k: int, *, scale: float = 1.0, dtype: torch.dtype = torch.float64, seed: int = 0
) -> GaussianMixture:
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(b, k, generator=g, dtype=dtype)
    means = scale * torch.randn(b, k, 3, generator=g, dtype=dtype)
    raw = 0.5 * torch.randn(b, k, 6, generator=g, dtype=dtype)
    raw[..., [0, 3, 5]] -= math.log(scale)
    return GaussianMixture(
        weights=torch.softmax(logits, -1),
        means=means,
        precision_factors=upper_triangular_from_raw(raw),
    )


def reference(gmm: GaussianMixture) -> MixtureSameFamily:
    u = gmm.precision_factors
    return MixtureSameFamily(
        Categorical(probs=gmm.weights),
        MultivariateNormal(gmm.means, precision_matrix=u.transpose(-1, -2) @ u),
    )


@pytest.mark.parametrize(("k", "scale"), [(1, 1.0), (4, 1.0), (10, 1e-3), (3, 0.05)])
def test_log_prob_matches_torch_distributions(k: int, scale: float) -> None:
    gmm = random_mixture(5, k, scale=scale, seed=k)
    x = scale * 1.5 * torch.randn(5, 64, 3, dtype=torch.float64, generator=torch.Generator())
    ours = gmm.log_prob(x)
    ref = reference(gmm).log_prob(x.transpose(0, 1)).transpose(0, 1)
    assert ours.shape == (5, 64)
    torch.testing.assert_close(ours, ref, rtol=1e-6, atol=0.0)


def test_from_logits_equals_explicit_construction() -> None:
    g = torch.Generator().manual_seed(3)
    logits, means, raw = (
        torch.randn(4, 3, generator=g),
        torch.randn(4, 3, 3, generator=g),
        (torch.randn(4, 3, 6, generator=g)),
    )
    a = GaussianMixture.from_logits(logits, means, raw, validate=True)
    b = GaussianMixture(
        weights=torch.softmax(logits, -1),
        means=means,
        precision_factors=upper_triangular_from_raw(raw),
    )
    x = torch.randn(4, 7, 3, generator=g)
    torch.testing.assert_close(a.log_prob(x), b.log_prob(x), rtol=1e-5, atol=1e-5)


def test_sample_moments_within_monte_carlo_error() -> None:
    gmm = random_mixture(3, 4, scale=0.01, seed=7)
    n = 200_000
    x = gmm.sample(n, generator=torch.Generator().manual_seed(1))
    assert x.shape == (3, n, 3)
    mean, cov = gmm.mean(), gmm.covariance()
    emp_mean = x.mean(1)
    centred = x - emp_mean[:, None]
    emp_cov = centred.transpose(1, 2) @ centred / (n - 1)
    # standard error of the mean per axis is sqrt(var / n); allow 5 sigma
    se = torch.sqrt(torch.diagonal(cov, dim1=1, dim2=2) / n)
    assert bool(((emp_mean - mean).abs() < 5 * se).all())
    # covariance entries: se(S_ij) <= sqrt((S_ii S_jj + S_ij^2) / n) for Gaussian-like tails;
    # mixtures have heavier tails, so allow 8 of those
    var = torch.diagonal(cov, dim1=1, dim2=2)
    se_cov = torch.sqrt((var[:, :, None] * var[:, None, :] + cov**2) / n)
    assert bool(((emp_cov - cov).abs() < 8 * se_cov).all())


def test_sample_is_reproducible_with_generator() -> None:
    gmm = random_mixture(2, 3)
    a = gmm.sample(10, generator=torch.Generator().manual_seed(5))
    b = gmm.sample(10, generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(a, b)


def test_covariances_invert_precision() -> None:
    gmm = random_mixture(2, 3, scale=1e-3)
    u = gmm.precision_factors
    prec = u.transpose(-1, -2) @ u
    eye = torch.eye(3, dtype=torch.float64).expand_as(prec)
    torch.testing.assert_close(gmm.covariances() @ prec, eye, rtol=0, atol=1e-8)


def test_affine_maps_density_consistently() -> None:
    gmm = random_mixture(2, 3)
    scale = torch.tensor([0.01, 0.02, 0.005], dtype=torch.float64)
    shift = torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64)
    out = gmm.affine(scale, shift)
    x = torch.randn(2, 9, 3, dtype=torch.float64)
    y = x * scale + shift
    # change of variables: p_y(y) = p_x(x) / prod(scale)
    torch.testing.assert_close(
        out.log_prob(y), gmm.log_prob(x) - torch.log(scale).sum(), rtol=1e-10, atol=1e-10
    )
    torch.testing.assert_close(
        out.log_prob(y),
        reference(out).log_prob(y.transpose(0, 1)).transpose(0, 1),
        rtol=1e-6,
        atol=0.0,
    )


def _extreme_parameters(dtype: torch.dtype):
    """Precisions 1e4 .. 1e7 per metre, weights down to 1e-30, points 1 m away."""
    b, k = 2, 4
    logits = torch.tensor([[0.0, -30.0, -69.0, 5.0], [0.0, 0.0, -80.0, -1.0]], dtype=dtype)
    means = torch.full((b, k, 3), 0.1, dtype=dtype)
    raw = torch.zeros(b, k, 6, dtype=dtype)
    raw[..., [0, 3, 5]] = torch.log(torch.tensor([1e4, 1e5, 1e6, 1e7], dtype=dtype))[None, :, None]
    raw[..., [1, 2, 4]] = 1e3
    x = torch.zeros(b, 5, 3, dtype=dtype)
    x[:, 0] = 0.1 + 1.0  # 1 m away along every axis
    x[:, 1] = 0.1
    x[:, 2] = 0.1 + 1e-3
    x[:, 3] = -1.0
    x[:, 4] = 0.1 - 1e-6
    return logits.requires_grad_(), means.requires_grad_(), raw.requires_grad_(), x


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradients_finite_at_extremes_from_logits(dtype: torch.dtype) -> None:
    logits, means, raw, x = _extreme_parameters(dtype)
    gmm = GaussianMixture.from_logits(logits, means, raw)
    lp = gmm.log_prob(x)
    assert bool(torch.isfinite(lp).all())
    (-lp.mean()).backward()
    for name, t in (("logits", logits), ("means", means), ("raw", raw)):
        assert t.grad is not None and bool(torch.isfinite(t.grad).all()), name


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradients_finite_at_extremes_from_weights(dtype: torch.dtype) -> None:
    w = torch.tensor([[1 - 2e-30, 1e-30, 1e-30], [0.5, 0.5 - 1e-20, 1e-20]], dtype=dtype)
    w.requires_grad_()
    means = torch.zeros(2, 3, 3, dtype=dtype, requires_grad=True)
    u = torch.diag_embed(torch.full((2, 3, 3), 1e5, dtype=dtype)).requires_grad_()
    x = torch.ones(2, 4, 3, dtype=dtype)
    lp = GaussianMixture(weights=w, means=means, precision_factors=u).log_prob(x)
    assert bool(torch.isfinite(lp).all())
    lp.sum().backward()
    for name, t in (("weights", w), ("means", means), ("precision_factors", u)):
        assert t.grad is not None and bool(torch.isfinite(t.grad).all()), name


def test_millimetre_spread_log_prob_matches_float64() -> None:
    gmm64 = random_mixture(3, 5, scale=1e-3, seed=11)
    gmm32 = gmm64.to(torch.float32)
    x = 0.2 + 2e-3 * torch.randn(3, 32, 3, dtype=torch.float64)
    gmm64 = gmm64.affine(
        torch.ones(3, dtype=torch.float64), torch.full((3,), 0.2, dtype=torch.float64)
    )
    gmm32 = gmm32.affine(torch.ones(3), torch.full((3,), 0.2))
    lp64 = gmm64.log_prob(x)
    lp32 = gmm32.log_prob(x.float()).double()
    # float32 position error ~1e-8 m against 1e-3 m spreads: a small absolute error in nats
    assert float((lp64 - lp32).abs().max()) < 0.05


def test_indexing_and_numpy_round_trip() -> None:
    gmm = random_mixture(4, 2)
    assert gmm.batch_size == 4 and gmm.n_components == 2 and len(gmm) == 4
    one = gmm[2]
    assert one.batch_size == 1
    torch.testing.assert_close(one.means, gmm.means[2:3])
    assert gmm[-1].batch_size == 1
    sub = gmm[torch.tensor([0, 3])]
    assert sub.batch_size == 2
    arrays = gmm.to_numpy()
    back = GaussianMixture.from_numpy(
        arrays["weights"], arrays["means"], arrays["precision_factors"]
    )
    x = torch.randn(4, 3, 3, dtype=torch.float64)
    torch.testing.assert_close(back.log_prob(x), gmm.log_prob(x))
    assert isinstance(arrays["means"], np.ndarray)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weights": [[0.5, 0.6]]}, "sum to 1"),
        ({"weights": [[1.5, -0.5]]}, "non-negative"),
        ({"means": np.zeros((1, 2, 2))}, r"means: expected shape \[B, K, 3\]"),
        ({"precision_factors": np.ones((1, 2, 3, 3))}, "upper triangular"),
        ({"precision_factors": np.zeros((1, 2, 3, 3))}, "diagonal must be positive"),
        ({"means": np.full((1, 2, 3), np.nan)}, "means: contains NaN"),
    ],
)
def test_bad_parameters_raise(kwargs: dict, match: str) -> None:
    args = {
        "weights": [[0.5, 0.5]],
        "means": np.zeros((1, 2, 3)),
        "precision_factors": np.broadcast_to(np.eye(3), (1, 2, 3, 3)).copy(),
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        GaussianMixture(**args)


def test_bad_points_raise() -> None:
    gmm = random_mixture(2, 2)
    with pytest.raises(ValueError, match=r"x: expected shape \[B=2, N, 3\]"):
        gmm.log_prob(torch.zeros(3, 4, 3))
    with pytest.raises(ValueError, match="n must be a positive integer"):
        gmm.sample(0)
