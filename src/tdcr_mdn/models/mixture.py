"""Batched 3-D Gaussian mixtures parameterised by upper-triangular precision factors.

Component ``i`` of batch element ``b`` is N(mu_bi, (U_bi^T U_bi)^-1) with ``U`` upper
triangular and a positive diagonal (Kruse 2020). The density never needs a matrix
inverse:

    log N(x | mu, (U^T U)^-1) = sum_j log U_jj - 0.5 ||U (x - mu)||^2 - 1.5 log(2 pi)

and the mixture combines components by logsumexp with log weights, so near-zero
weights, millimetre spreads and points metres away from every component stay finite.
Sampling solves U y = z for z ~ N(0, I) instead of forming a covariance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

_LOG_2PI = math.log(2.0 * math.pi)

ArrayLike = Tensor | np.ndarray | Sequence[Any]


def _as_float_tensor(name: str, value: ArrayLike) -> Tensor:
    if isinstance(value, Tensor):
        t = value
    elif isinstance(value, np.ndarray | list | tuple):
        t = torch.as_tensor(np.asarray(value))
    else:
        raise TypeError(
            f"{name}: expected a torch.Tensor or numpy array, got {type(value).__name__}"
        )
    if not torch.is_floating_point(t):
        t = t.to(torch.get_default_dtype())
    return t


class GaussianMixture:
    """A batch of ``B`` Gaussian mixtures with ``K`` components each, in 3-D.

    Args:
        weights: ``[B, K]`` mixture weights (non-negative, each row sums to 1).
        means: ``[B, K, 3]`` component means, metres.
        precision_factors: ``[B, K, 3, 3]`` upper-triangular ``U`` with a positive
            diagonal, per metre; the precision matrix is ``U^T U``.
        log_weights: ``[B, K]`` log weights, instead of ``weights`` (exact for weights
            too small for float32, e.g. from ``log_softmax``).
        precision_log_diagonal: optional ``[B, K, 3]`` ``log diag(U)``; when the
            diagonal was made by ``exp`` this keeps the log-determinant exact.
        validate: check shapes, finiteness, triangularity, positivity and
            normalisation (raises ValueError naming the field).

    Units: whatever the means are in (metres in the public API); ``log_prob`` is then
    a log density per cubic metre (nats).
    """

    def __init__(
        self,
        weights: ArrayLike | None = None,
        means: ArrayLike | None = None,
        precision_factors: ArrayLike | None = None,
        *,
        log_weights: ArrayLike | None = None,
        precision_log_diagonal: ArrayLike | None = None,
        validate: bool = True,
    ) -> None:
        if means is None or precision_factors is None:
            raise TypeError("GaussianMixture needs means= and precision_factors=")
        if (weights is None) == (log_weights is None):
            raise TypeError("GaussianMixture needs exactly one of weights= or log_weights=")
        means_t = _as_float_tensor("means", means)
        factors_t = _as_float_tensor("precision_factors", precision_factors).to(means_t)
        if log_weights is not None:
            logw = _as_float_tensor("log_weights", log_weights).to(means_t)
        else:
            w = _as_float_tensor("weights", weights).to(means_t)
            if validate:
                _check_weights(w.detach())
            logw = torch.log(w)
        if precision_log_diagonal is not None:
            logdiag = _as_float_tensor("precision_log_diagonal", precision_log_diagonal)
            logdiag = logdiag.to(means_t)
        else:
            logdiag = None
        if validate:
            field = "weights" if log_weights is None else "log_weights"
            checked = [t.detach() for t in (logw, means_t, factors_t)]
            checked_diag = None if logdiag is None else logdiag.detach()
            _check_shapes(*checked, checked_diag, field)
            _check_values(*checked, checked_diag, field)
        if logdiag is None:
            logdiag = torch.log(torch.diagonal(factors_t, dim1=-2, dim2=-1))
        self._log_weights = logw
        self._means = means_t
        self._factors = factors_t
        self._log_diag = logdiag

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_parts(
        cls, log_weights: Tensor, means: Tensor, precision_factors: Tensor, log_diagonal: Tensor
    ) -> GaussianMixture:
        """The mixture of parts that are consistent by construction (normalised
        ``log_weights [B, K]``, ``means [B, K, 3]``, upper-triangular ``precision_factors
        [B, K, 3, 3]`` whose diagonal is ``exp(log_diagonal [B, K, 3])``, one float dtype),
        taken as they are: no conversion, no validation. For the forward passes that
        compute them so (``tdcr_mdn.models.fast.FusedMDN.mixture``); anything else should
        use the constructor, which checks."""
        mixture = cls.__new__(cls)
        mixture._log_weights = log_weights
        mixture._means = means
        mixture._factors = precision_factors
        mixture._log_diag = log_diagonal
        return mixture

    @classmethod
    def from_logits(
        cls,
        logits: Tensor,
        means: Tensor,
        raw_precision_factors: Tensor,
        *,
        validate: bool = False,
    ) -> GaussianMixture:
        """Build from unconstrained network outputs.

        Args:
            logits: ``[B, K]`` mixture logits (weights = softmax).
            means: ``[B, K, 3]``.
            raw_precision_factors: ``[B, K, 6]`` entries of ``U`` in row-major
                upper-triangular order ``(00, 01, 02, 11, 12, 22)``; the three diagonal
                entries are log values (``U_jj = exp(raw_jj)``).
        """
        if raw_precision_factors.shape[-1] != 6:
            raise ValueError(
                "raw_precision_factors: last dimension must be 6 (upper triangle of 3x3), "
                f"got shape {tuple(raw_precision_factors.shape)}"
            )
        log_diag = raw_precision_factors[..., [0, 3, 5]]
        factors = upper_triangular_from_raw(raw_precision_factors)
        return cls(
            log_weights=torch.log_softmax(logits, dim=-1),
            means=means,
            precision_factors=factors,
            precision_log_diagonal=log_diag,
            validate=validate,
        )

    @classmethod
    def from_numpy(
        cls,
        weights: np.ndarray,
        means: np.ndarray,
        precision_factors: np.ndarray,
        *,
        validate: bool = True,
    ) -> GaussianMixture:
        """Build from numpy arrays (shapes as in the constructor); dtype is kept."""
        return cls(
            weights=torch.from_numpy(np.ascontiguousarray(weights)),
            means=torch.from_numpy(np.ascontiguousarray(means)),
            precision_factors=torch.from_numpy(np.ascontiguousarray(precision_factors)),
            validate=validate,
        )

    def to_numpy(self) -> dict[str, np.ndarray]:
        """``{"weights" [B, K], "log_weights" [B, K], "means" [B, K, 3] m,
        "precision_factors" [B, K, 3, 3] 1/m}`` as detached numpy arrays."""
        return {
            "weights": self.weights.detach().cpu().numpy(),
            "log_weights": self._log_weights.detach().cpu().numpy(),
            "means": self._means.detach().cpu().numpy(),
            "precision_factors": self._factors.detach().cpu().numpy(),
        }

    # ------------------------------------------------------------------ properties
    @property
    def weights(self) -> Tensor:
        """``[B, K]`` mixture weights."""
        return torch.exp(self._log_weights)

    @property
    def log_weights(self) -> Tensor:
        """``[B, K]`` log mixture weights."""
        return self._log_weights

    @property
    def means(self) -> Tensor:
        """``[B, K, 3]`` component means."""
        return self._means

    @property
    def precision_factors(self) -> Tensor:
        """``[B, K, 3, 3]`` upper-triangular precision factors ``U`` (precision ``U^T U``)."""
        return self._factors

    @property
    def precision_log_diagonal(self) -> Tensor:
        """``[B, K, 3]`` ``log diag(U)``; summed it is ``log det U`` = ``0.5 log det P``."""
        return self._log_diag

    @property
    def batch_size(self) -> int:
        return self._means.shape[0]

    @property
    def n_components(self) -> int:
        return self._means.shape[1]

    @property
    def dtype(self) -> torch.dtype:
        return self._means.dtype

    @property
    def device(self) -> torch.device:
        return self._means.device

    def __len__(self) -> int:
        return self.batch_size

    def __repr__(self) -> str:
        return (
            f"GaussianMixture(batch_size={self.batch_size}, n_components={self.n_components}, "
            f"dtype={self.dtype})"
        )

    def __getitem__(
        self, idx: int | slice | Tensor | np.ndarray | Sequence[int]
    ) -> GaussianMixture:
        """Sub-batch; an integer index keeps the batch dimension (a batch of one)."""
        if isinstance(idx, int | np.integer):
            i = int(idx)
            if not -self.batch_size <= i < self.batch_size:
                raise IndexError(f"index {i} out of range for batch_size {self.batch_size}")
            idx = slice(i, i + 1) if i != -1 else slice(i, None)
        return GaussianMixture(
            log_weights=self._log_weights[idx],
            means=self._means[idx],
            precision_factors=self._factors[idx],
            precision_log_diagonal=self._log_diag[idx],
            validate=False,
        )

    def to(self, *args: Any, **kwargs: Any) -> GaussianMixture:
        """Move/cast every tensor (same arguments as ``Tensor.to``)."""
        return GaussianMixture(
            log_weights=self._log_weights.to(*args, **kwargs),
            means=self._means.to(*args, **kwargs),
            precision_factors=self._factors.to(*args, **kwargs),
            precision_log_diagonal=self._log_diag.to(*args, **kwargs),
            validate=False,
        )

    def detach(self) -> GaussianMixture:
        return GaussianMixture(
            log_weights=self._log_weights.detach(),
            means=self._means.detach(),
            precision_factors=self._factors.detach(),
            precision_log_diagonal=self._log_diag.detach(),
            validate=False,
        )

    # ------------------------------------------------------------------ densities
    def component_log_prob(self, x: Tensor) -> Tensor:
        """``x [B, N, 3] -> [B, K, N]``: ``log w_i + log N_i(x)`` for every component."""
        x = self._check_points(x)
        diff = x[:, None, :, :] - self._means[:, :, None, :]  # [B, K, N, 3]
        y = torch.einsum("bkij,bknj->bkni", self._factors, diff)
        maha = (y * y).sum(-1)  # [B, K, N]
        log_norm = self._log_diag.sum(-1) - 1.5 * _LOG_2PI  # [B, K]
        return (self._log_weights + log_norm)[:, :, None] - 0.5 * maha

    def log_prob(self, x: Tensor) -> Tensor:
        """Log density ``x [B, N, 3] -> [B, N]`` (nats; per m^3 when x is in metres)."""
        return torch.logsumexp(self.component_log_prob(x), dim=1)

    def responsibilities(self, x: Tensor) -> Tensor:
        """Posterior component probabilities ``x [B, N, 3] -> [B, K, N]``."""
        return torch.softmax(self.component_log_prob(x), dim=1)

    # ------------------------------------------------------------------ moments
    def covariances(self) -> Tensor:
        """``[B, K, 3, 3]`` component covariances ``U^-1 U^-T``."""
        eye = torch.eye(3, dtype=self.dtype, device=self.device).expand_as(self._factors)
        u_inv = torch.linalg.solve_triangular(self._factors, eye, upper=True)
        return u_inv @ u_inv.transpose(-1, -2)

    def mean(self) -> Tensor:
        """``[B, 3]`` mixture mean ``sum_i w_i mu_i``."""
        return (self.weights[..., None] * self._means).sum(1)

    def covariance(self) -> Tensor:
        """``[B, 3, 3]`` mixture covariance ``sum_i w_i (S_i + mu_i mu_i^T) - m m^T``."""
        w = self.weights[..., None, None]
        mu = self._means
        second = (w * (self.covariances() + mu[..., :, None] * mu[..., None, :])).sum(1)
        m = self.mean()
        return second - m[:, :, None] * m[:, None, :]

    # ------------------------------------------------------------------ sampling
    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """Draw ``n`` points from every mixture: ``-> [B, n, 3]`` (no gradient)."""
        if not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"sample: n must be a positive integer, got {n!r}")
        n = int(n)
        with torch.no_grad():
            probs = self.weights
            comp = torch.multinomial(probs, n, replacement=True, generator=generator)  # [B, n]
            b = torch.arange(self.batch_size, device=self.device)[:, None]
            u = self._factors[b, comp]  # [B, n, 3, 3]
            mu = self._means[b, comp]  # [B, n, 3]
            z = torch.randn(
                (self.batch_size, n, 3, 1),
                dtype=self.dtype,
                device=self.device,
                generator=generator,
            )
            y = torch.linalg.solve_triangular(u, z, upper=True)[..., 0]
            return mu + y

    # ------------------------------------------------------------------ transforms
    def affine(self, scale: Tensor, shift: Tensor) -> GaussianMixture:
        """The mixture of ``y = scale * x + shift`` (per-axis ``scale [3] > 0``, ``shift [3]``).

        Used to map a mixture from normalised coordinates to metres: means scale and
        shift, ``U`` divides its columns by ``scale`` (stays upper triangular) and
        ``log det U`` drops by ``sum log scale``.
        """
        scale = torch.as_tensor(scale, dtype=self.dtype, device=self.device).reshape(3)
        shift = torch.as_tensor(shift, dtype=self.dtype, device=self.device).reshape(3)
        if not bool((scale > 0).all()) or not bool(torch.isfinite(scale).all()):
            raise ValueError(
                f"affine: scale must be finite and positive per axis, got {scale.tolist()}"
            )
        if not bool(torch.isfinite(shift).all()):
            raise ValueError(f"affine: shift must be finite, got {shift.tolist()}")
        return GaussianMixture(
            log_weights=self._log_weights,
            means=self._means * scale + shift,
            precision_factors=self._factors / scale,
            precision_log_diagonal=self._log_diag - torch.log(scale),
            validate=False,
        )

    # ------------------------------------------------------------------ checks
    def _check_points(self, x: Tensor) -> Tensor:
        x = _as_float_tensor("x", x)
        if x.dim() != 3 or x.shape[0] != self.batch_size or x.shape[2] != 3:
            raise ValueError(f"x: expected shape [B={self.batch_size}, N, 3], got {tuple(x.shape)}")
        return x.to(self._means)


def upper_triangular_from_raw(raw: Tensor) -> Tensor:
    """``[..., 6] -> [..., 3, 3]``: row-major upper triangle with exponentiated diagonal."""
    d0, u01, u02, d1, u12, d2 = raw.unbind(-1)
    zero = torch.zeros_like(d0)
    rows = (
        torch.stack((torch.exp(d0), u01, u02), -1),
        torch.stack((zero, torch.exp(d1), u12), -1),
        torch.stack((zero, zero, torch.exp(d2)), -1),
    )
    return torch.stack(rows, -2)


def normalisation_tolerance(dtype: torch.dtype) -> float:
    """How far from 1 a row of weights may sum (and ``log diag U`` from
    ``precision_log_diagonal``) in a dtype: float64 1e-6, float32 1e-4, half 1e-2.

    float64 gets 1e-6, not its own rounding: float64 arrays often carry weights computed
    in float32 (a K = 10 row of float32 softmax weights sums to 1 within about 6e-7); an
    error of 1e-6 changes a probability by one part in a million, while the faults this
    guards against (unnormalised logits, weights summing to 0.2 or 2) are far larger."""
    eps = torch.finfo(dtype).eps
    return 1e-6 if eps < 1e-10 else 1e-4 if eps < 1e-5 else 1e-2


def _index(flat: int, shape: tuple[int, ...]) -> list[int]:
    return [int(i) for i in np.unravel_index(int(flat), shape)]


def _check_weights(w: Tensor) -> None:
    if w.dim() != 2:
        raise ValueError(f"weights: expected shape [B, K], got {tuple(w.shape)}")
    if not bool(torch.isfinite(w).all()):
        bad = _index(int((~torch.isfinite(w)).flatten().nonzero()[0, 0]), tuple(w.shape))
        raise ValueError(
            f"weights: must be finite, weights{bad}={float(w[tuple(bad)])}; "
            "allowed are finite non-negative rows summing to 1"
        )
    if bool((w < 0).any()):
        bad = _index(int(w.flatten().argmin()), tuple(w.shape))
        raise ValueError(
            f"weights: must be non-negative, weights{bad}={float(w[tuple(bad)])}; "
            "allowed are finite non-negative rows summing to 1"
        )


def _check_normalised(logw: Tensor, field: str) -> None:
    """Every row of ``exp(logw)`` sums to 1 within :func:`normalisation_tolerance`."""
    if logw.numel() == 0:
        return
    sums = torch.logsumexp(logw.double(), -1).exp()
    tol = normalisation_tolerance(logw.dtype)
    err = (sums - 1).abs()
    i = int(err.argmax())
    if float(err[i]) > tol:
        what = "weights" if field == "weights" else "exp(log_weights)"
        raise ValueError(
            f"{field}: every row of {what} must sum to 1 (within {tol:g} for {logw.dtype}), "
            f"row {i} sums to {float(sums[i]):.9g}; normalise them first (log_softmax)"
        )


def _check_log_diagonal(logdiag: Tensor, factors: Tensor) -> None:
    """``precision_log_diagonal`` equals ``log diag(U)`` within the dtype's tolerance."""
    if logdiag.numel() == 0:
        return
    if not bool((~torch.isnan(logdiag)).all()) or bool((logdiag == math.inf).any()):
        raise ValueError("precision_log_diagonal: contains NaN or +inf")
    diag = torch.diagonal(factors, dim1=-2, dim2=-1).double()
    tiny = torch.finfo(factors.dtype).tiny
    # a diagonal entry below the smallest normal number has too few digits for a log: the
    # log value then only has to be that small too
    normal = diag >= tiny
    have = torch.where(normal, torch.log(diag.clamp_min(tiny)), math.log(tiny))
    want = torch.where(normal, logdiag.double(), logdiag.double().clamp_min(math.log(tiny)))
    err = (have - want).abs()
    tol = normalisation_tolerance(factors.dtype)
    flat = int(err.flatten().argmax())
    if float(err.flatten()[flat]) > tol:
        at = tuple(_index(flat, tuple(err.shape)))
        raise ValueError(
            f"precision_log_diagonal: must equal log(diag(precision_factors)) within {tol:g} "
            f"for {factors.dtype}; largest disagreement {float(err[at]):.4g} at {list(at)} "
            f"(precision_log_diagonal {float(logdiag[at]):.6g}, log U_jj {float(have[at]):.6g})"
        )


def _check_shapes(
    logw: Tensor, means: Tensor, factors: Tensor, logdiag: Tensor | None, field: str
) -> None:
    if means.dim() != 3 or means.shape[-1] != 3:
        raise ValueError(f"means: expected shape [B, K, 3], got {tuple(means.shape)}")
    b, k, _ = means.shape
    if k < 1:
        raise ValueError("means: a mixture needs at least one component (K >= 1)")
    if tuple(logw.shape) != (b, k):
        raise ValueError(f"{field}: expected shape [B={b}, K={k}], got {tuple(logw.shape)}")
    if tuple(factors.shape) != (b, k, 3, 3):
        raise ValueError(
            f"precision_factors: expected shape [B={b}, K={k}, 3, 3], got {tuple(factors.shape)}"
        )
    if logdiag is not None and tuple(logdiag.shape) != (b, k, 3):
        raise ValueError(
            f"precision_log_diagonal: expected shape [{b}, {k}, 3], got {tuple(logdiag.shape)}"
        )


def _check_values(
    logw: Tensor, means: Tensor, factors: Tensor, logdiag: Tensor | None, field: str
) -> None:
    if not bool(torch.isfinite(means).all()):
        raise ValueError("means: contains NaN or inf")
    if not bool(torch.isfinite(factors).all()):
        raise ValueError("precision_factors: contains NaN or inf")
    if bool(torch.isnan(logw).any()) or bool((logw == math.inf).any()):
        raise ValueError(f"{field}: contains NaN or +inf")
    if bool((torch.logsumexp(logw, -1) == -math.inf).any()):
        raise ValueError(f"{field}: a mixture has all weights zero")
    _check_normalised(logw, field)
    lower = torch.tril(factors, diagonal=-1)
    if bool((lower != 0).any()):
        raise ValueError(
            "precision_factors: must be upper triangular (entries below the diagonal are "
            f"nonzero, largest {float(lower.abs().max()):.3g})"
        )
    diag = torch.diagonal(factors, dim1=-2, dim2=-1)
    if bool((diag <= 0).any()):
        raise ValueError(
            f"precision_factors: diagonal must be positive, smallest entry {float(diag.min()):.3g}"
        )
    if logdiag is not None:
        _check_log_diagonal(logdiag, factors)
