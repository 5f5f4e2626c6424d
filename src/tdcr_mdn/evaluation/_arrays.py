"""Input checks and conversions shared by the evaluation metrics.

Clouds of captured points have a different size per configuration. Every metric
accepts them either as a list of ``[n_i, 3]`` arrays or as a padded ``[B, N, 3]``
array with a boolean ``mask [B, N]`` (True = a real point), and reads them one
configuration at a time through ``CloudSet`` (float64, validated on access).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from tdcr_mdn.models import GaussianMixture

Clouds = np.ndarray | torch.Tensor | Sequence[Any]

# Largest B * K * N block handed to GaussianMixture.log_prob at once (it forms a
# [B, K, N, 3] float64 intermediate: 2e6 entries are about 50 MB).
_LOG_PROB_BLOCK = 2_000_000


def to_numpy(value: Any, name: str) -> np.ndarray:
    """A numpy view/copy of a tensor or array-like (no dtype change)."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, list | tuple):
        return np.asarray(value)
    raise TypeError(f"{name}: expected a numpy array or torch.Tensor, got {type(value).__name__}")


def as_float64(value: Any, name: str) -> np.ndarray:
    arr = to_numpy(value, name)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name}: expected a real-valued array, got dtype {arr.dtype}")
    return np.asarray(arr, dtype=np.float64)


def as_points(value: Any, name: str, *, min_points: int = 1) -> np.ndarray:
    """``[n, 3]`` float64, finite, with at least ``min_points`` rows."""
    arr = as_float64(value, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape [n, 3], got {arr.shape}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name}: needs at least {min_points} points, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


class CloudSet(Sequence[np.ndarray]):
    """Read-only view of ``B`` clouds of captured points.

    ``x`` is a list of ``B`` arrays ``[n_i, 3]`` (then ``mask`` must be None) or a padded
    ``[B, N, 3]`` array/tensor with an optional boolean ``mask [B, N]`` (True = a real
    point). Nothing is copied up front: item ``i`` is a fresh, validated float64
    ``[n_i, 3]`` array, so memory stays at one cloud however large the split.
    """

    def __init__(
        self, x: Clouds, mask: Any = None, *, batch_size: int | None = None, name: str = "x"
    ) -> None:
        self._name = name
        if isinstance(x, CloudSet):
            if mask is not None:
                raise ValueError(f"{name}: mask must be None when the clouds are a CloudSet")
            self._items, self._padded, self._mask = x._items, x._padded, x._mask
            self.sizes = x.sizes
        elif isinstance(x, list | tuple):
            if mask is not None:
                raise ValueError(f"{name}: mask must be None when the clouds are given as a list")
            if not x:
                raise ValueError(f"{name}: empty list of clouds")
            items = [to_numpy(c, f"{name}[{i}]") for i, c in enumerate(x)]
            for i, c in enumerate(items):
                if c.ndim != 2 or c.shape[1] != 3:
                    raise ValueError(f"{name}[{i}]: expected shape [n, 3], got {c.shape}")
            self._items, self._padded, self._mask = items, None, None
            self.sizes = np.array([len(c) for c in items], dtype=np.int64)
        else:
            padded = to_numpy(x, name)
            if padded.ndim != 3 or padded.shape[2] != 3:
                raise ValueError(f"{name}: expected shape [B, N, 3], got {padded.shape}")
            if mask is not None:
                valid = to_numpy(mask, "mask")
                if valid.dtype != np.bool_:
                    raise TypeError(f"mask: expected a boolean array, got dtype {valid.dtype}")
                if valid.shape != padded.shape[:2]:
                    raise ValueError(
                        f"mask: expected shape {padded.shape[:2]} (the [B, N] of {name}), "
                        f"got {valid.shape}"
                    )
                self.sizes = valid.sum(axis=1).astype(np.int64)
            else:
                valid = None
                self.sizes = np.full(padded.shape[0], padded.shape[1], dtype=np.int64)
            self._items, self._padded, self._mask = None, padded, valid
        empty = np.flatnonzero(self.sizes == 0)
        if empty.size:
            raise ValueError(f"{name}: configuration {int(empty[0])} has no (unmasked) points")
        if batch_size is not None and len(self) != batch_size:
            raise ValueError(
                f"{name}: has {len(self)} configurations but the mixture has "
                f"batch_size {batch_size}"
            )

    def __len__(self) -> int:
        return len(self.sizes)

    def __getitem__(self, i: int) -> np.ndarray:  # type: ignore[override]
        if not isinstance(i, int | np.integer):
            raise TypeError(f"{self._name}: index with an integer, got {type(i).__name__}")
        if not -len(self) <= i < len(self):
            raise IndexError(f"{self._name}: index {i} out of range for {len(self)} clouds")
        i = int(i) % len(self)
        if self._items is not None:
            cloud = self._items[i]
        elif self._mask is not None:
            cloud = self._padded[i][self._mask[i]]
        else:
            cloud = self._padded[i]
        return as_points(cloud, f"{self._name}[{i}]")


def as_backbones(
    value: Any, *, batch_size: int | None = None, name: str = "backbones"
) -> np.ndarray:
    """True backbones as ``[B, S, 3]`` float64.

    ``[B, M, S, 3]`` (one backbone per trial, as stored in ``backbones.npy``) is reduced
    to the node-wise mean over the ``M`` trials: the mean true shape of the
    configuration (nodes share arc lengths across trials, the rod being inextensible).
    """
    arr = as_float64(value, name)
    if arr.ndim == 4 and arr.shape[-1] == 3:
        arr = arr.mean(axis=1)
    if arr.ndim != 3 or arr.shape[-1] != 3 or arr.shape[1] < 2:
        raise ValueError(f"{name}: expected shape [B, S>=2, 3] or [B, M, S, 3], got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    if batch_size is not None and arr.shape[0] != batch_size:
        raise ValueError(
            f"{name}: has {arr.shape[0]} configurations, expected {batch_size} (the batch)"
        )
    return arr


def check_mixture(gmm: Any, name: str = "gmm") -> GaussianMixture:
    """The mixture as detached float64 on the CPU (metrics are computed in float64)."""
    if not isinstance(gmm, GaussianMixture):
        raise TypeError(
            f"{name}: expected a tdcr_mdn.models.GaussianMixture, got {type(gmm).__name__}"
        )
    return gmm.detach().to(device="cpu", dtype=torch.float64)


def cloud_log_prob(gmm: GaussianMixture, cloud: np.ndarray) -> np.ndarray:
    """``log p(x)`` of one mixture (batch of one) at ``cloud [n, 3]`` m -> ``[n]`` float64."""
    return mixture_log_prob(gmm, cloud[None])[0]


def mixture_log_prob(gmm: GaussianMixture, points: np.ndarray) -> np.ndarray:
    """``log p_b(x)`` for ``points [B, N, 3]`` m -> ``[B, N]`` float64 nats (per m^3).

    Works in blocks of configurations and points so memory stays bounded.
    """
    b_total, n_total, _ = points.shape
    k = gmm.n_components
    out = np.empty((b_total, n_total))
    n_chunk = max(1, min(n_total, _LOG_PROB_BLOCK // k))
    b_chunk = max(1, _LOG_PROB_BLOCK // (k * n_chunk))
    x = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float64))
    with torch.no_grad():
        for b0 in range(0, b_total, b_chunk):
            sub = gmm[b0 : b0 + b_chunk]
            for n0 in range(0, n_total, n_chunk):
                block = x[b0 : b0 + b_chunk, n0 : n0 + n_chunk]
                out[b0 : b0 + b_chunk, n0 : n0 + n_chunk] = sub.log_prob(block).numpy()
    return out


def make_generator(seed: int) -> torch.Generator:
    if not isinstance(seed, int | np.integer):
        raise TypeError(f"seed: expected an integer, got {type(seed).__name__}")
    return torch.Generator().manual_seed(int(seed))


def check_positive_int(value: Any, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def as_cloud_list(x: Clouds, mask: Any = None, *, name: str = "x") -> list[np.ndarray]:
    """All clouds as a list of validated float64 ``[n_i, 3]`` arrays (see ``CloudSet``)."""
    return list(CloudSet(x, mask, name=name))
