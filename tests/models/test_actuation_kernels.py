"""The compiled sampling loops against the numpy formulas they replace."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.models.actuation import advance_memory, motion_memory
from tdcr_mdn.models.actuation_kernels import pick_offsets, play_memory


def _numpy_pick(weights, means, tril, u, z):
    """The broadcasting formula: inverse-CDF component, then ``mu_k + L_k z``."""
    k = (u[..., None] > np.cumsum(weights, axis=-1)).sum(-1).clip(max=weights.shape[-1] - 1)
    b = np.broadcast_to(np.arange(weights.shape[0])[None], k.shape)
    mean, factor = means[b, k], tril[b, k]
    return mean + np.einsum("sbij,sbj->sbi", factor, np.broadcast_to(z, mean.shape))


@pytest.mark.parametrize("per_sample", [True, False])
def test_pick_offsets_is_the_inverse_cdf_pick(per_sample: bool) -> None:
    rng = np.random.default_rng(0)
    B, K, T, S = 7, 4, 3, 50
    weights = rng.dirichlet(np.ones(K), size=B)
    weights[0] = [0.0, 1.0, 0.0, 0.0]  # a component with no weight is never picked
    means = rng.normal(size=(B, K, T))
    tril = np.tril(rng.normal(size=(B, K, T, T)))
    if per_sample:  # one uniform and normal per sample along all configurations
        u, z = rng.random((S, 1)), rng.normal(size=(S, 1, T))
    else:  # one per configuration
        u, z = rng.random((1, B)), rng.normal(size=(1, B, T))
    u[0, 0] = 1.0  # rounding: the sum of the weights may fall below 1
    got = pick_offsets(weights, means, tril, u, z)
    assert got.shape == (u.shape[0], B, T)
    np.testing.assert_allclose(got, _numpy_pick(weights, means, tril, u, z), rtol=0, atol=1e-14)
    expected_first = means[0, 1] + np.einsum("ij,sj->si", tril[0, 1], z[:, 0])
    np.testing.assert_allclose(got[:, 0], expected_first, rtol=0, atol=1e-14)


def test_pick_offsets_refuses_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="tril"):
        pick_offsets(np.ones((2, 1)), np.zeros((2, 1, 3)), np.zeros((2, 1, 2, 2)), np.zeros(1),
                     np.zeros((1, 1, 3)))  # fmt: skip
    with pytest.raises(ValueError, match="means"):
        pick_offsets(np.ones((2, 1)), np.zeros((3, 1, 3)), np.zeros((3, 1, 3, 3)), np.zeros(1),
                     np.zeros((1, 1, 3)))  # fmt: skip


def test_play_memory_is_motion_memory_then_advance_memory() -> None:
    rng = np.random.default_rng(1)
    width = 4e-4
    states = np.cumsum(rng.normal(scale=3e-4, size=(60, 4)), axis=0)
    starts = rng.uniform(-2e-3, 2e-3, size=(25, 4))
    expected = np.empty((25, 60, 4))
    expected[:, 0] = motion_memory(states[0], starts, width)
    for w in range(1, 60):
        expected[:, w] = advance_memory(expected[:, w - 1], states[w - 1], states[w], width)
    got = play_memory(states, starts, width)
    np.testing.assert_array_equal(got, expected)
    assert 0.0 < np.mean(np.abs(got) == 1.0) < 1.0  # both regimes occur
    with pytest.raises(ValueError, match="width"):
        play_memory(states, starts, 0.0)
    with pytest.raises(ValueError, match="starts"):
        play_memory(states, starts[:, :3], width)
