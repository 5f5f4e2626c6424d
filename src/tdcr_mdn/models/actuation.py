"""The robot's actuation uncertainty: a mixture density network over effective displacements.

A tendon-driven robot does not feel the commanded displacements ``d``: friction and slack
shift each tendon by an offset that depends on how it got there. Fitting the Cosserat body
to each capture (``tdcr_mdn.robot.inverse.fit_actuation``) gives one realised effective
displacement ``d_eff`` per capture; this network learns the conditional distribution of the
offsets ``delta = d_eff - d`` given ``d``:

    p(delta | d) = sum_k w_k(d) N(delta | mu_k(d), L_k(d) L_k(d)^T)        [T-dimensional]

with ``L_k`` lower triangular, its diagonal exponentiated. Inputs are standardised with
training statistics and offsets divided by a per-tendon scale inside the network, so
sub-millimetre offsets are numbers of order one; :meth:`parameters` returns metres.

Pushed through the robot's kinematics, samples of ``d + delta`` are samples of the robot's
whole shape (``tdcr_mdn.planning.risk.RiskModel``). Checkpoints hold plain values only
(``weights_only=True``), like ``MixtureDensityNetwork``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

from tdcr_mdn.io import atomic_open
from tdcr_mdn.models.network import ACTIVATIONS, _plain

ACTUATION_FORMAT = "tdcr-mdn/actuation"
ACTUATION_FORMAT_VERSION = 1


def _vector(name: str, value: Sequence[float] | None, n: int, fill: float) -> Tensor:
    if value is None:
        return torch.full((n,), fill, dtype=torch.float32)
    t = torch.as_tensor(np.asarray(value, dtype=np.float64), dtype=torch.float32).reshape(-1)
    if t.numel() != n or not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}: expected {n} finite values, got {t.tolist()}")
    return t


class ActuationMDN(nn.Module):
    """``[B, T]`` commanded displacements (m) -> a K-component mixture over offsets ``[B, T]`` m.

    Args:
        n_tendons: T.
        n_components: K.
        width, depth, activation: the fully connected trunk.
        input_mean, input_scale: ``[T]`` m, standardisation of the commanded displacements.
        offset_scale: ``[T]`` m, the offsets are divided by it inside the network.
        robot_config: the robot the fitted captures came from (kept in the checkpoint).
    """

    def __init__(
        self,
        n_tendons: int,
        n_components: int = 4,
        width: int = 64,
        depth: int = 2,
        activation: str = "silu",
        input_mean: Sequence[float] | None = None,
        input_scale: Sequence[float] | None = None,
        offset_scale: Sequence[float] | None = None,
        robot_config: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        for name, value in (("n_tendons", n_tendons), ("n_components", n_components)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"actuation.{name}={value!r}: must be an integer >= 1")
        for name, value in (("width", width), ("depth", depth)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"actuation.{name}={value!r}: must be an integer >= 1")
        if activation not in ACTIVATIONS:
            raise ValueError(f"actuation.activation={activation!r}: allowed {sorted(ACTIVATIONS)}")
        self.n_tendons, self.n_components = int(n_tendons), int(n_components)
        self.width, self.depth, self.activation = int(width), int(depth), activation
        self.robot_config = _plain(robot_config) if robot_config is not None else None
        layers: list[nn.Module] = []
        size = self.n_tendons
        for _ in range(self.depth):
            layers += [nn.Linear(size, self.width), ACTIVATIONS[activation]()]
            size = self.width
        self.trunk = nn.Sequential(*layers)
        t, k = self.n_tendons, self.n_components
        self.logits_head = nn.Linear(size, k)
        self.means_head = nn.Linear(size, k * t)
        self.tril_head = nn.Linear(size, k * t * (t + 1) // 2)
        with torch.no_grad():  # start every component as the unit Gaussian, weights equal
            for head in (self.logits_head, self.tril_head):
                head.weight.mul_(0.1)
                head.bias.zero_()
        self.register_buffer("input_mean", _vector("input_mean", input_mean, t, 0.0))
        scale = _vector("input_scale", input_scale, t, 1.0)
        offsets = _vector("offset_scale", offset_scale, t, 1.0)
        if not bool((scale > 0).all()) or not bool((offsets > 0).all()):
            raise ValueError("input_scale and offset_scale must be positive")
        self.register_buffer("input_scale", scale)
        self.register_buffer("offset_scale", offsets)
        rows, cols = torch.tril_indices(t, t)
        self.register_buffer("_rows", rows, persistent=False)
        self.register_buffer("_cols", cols, persistent=False)

    @property
    def config(self) -> dict[str, Any]:
        """Plain constructor arguments; ``ActuationMDN(**config)`` rebuilds it."""
        return {
            "n_tendons": self.n_tendons,
            "n_components": self.n_components,
            "width": self.width,
            "depth": self.depth,
            "activation": self.activation,
            "input_mean": self.input_mean.tolist(),
            "input_scale": self.input_scale.tolist(),
            "offset_scale": self.offset_scale.tolist(),
            "robot_config": self.robot_config,
        }

    # ------------------------------------------------------------------ the mixture
    def normalised(self, commanded: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``[B, T]`` m -> ``(logits [B, K], means [B, K, T], scale_tril [B, K, T, T])`` of
        the offsets divided by ``offset_scale`` (differentiable)."""
        h = self.trunk((commanded - self.input_mean) / self.input_scale)
        b, k, t = h.shape[0], self.n_components, self.n_tendons
        raw = self.tril_head(h).view(b, k, -1)
        tril = raw.new_zeros(b, k, t, t)
        tril[..., self._rows, self._cols] = raw
        diagonal = torch.diagonal(tril, dim1=-2, dim2=-1)
        tril = tril - torch.diag_embed(diagonal) + torch.diag_embed(torch.exp(diagonal))
        return self.logits_head(h), self.means_head(h).view(b, k, t), tril

    def log_prob(self, commanded: Tensor, offsets: Tensor) -> Tensor:
        """``log p(offsets | commanded)``, nats per m^T: ``[B, T]``, ``[B, T]`` m -> ``[B]``."""
        logits, means, tril = self.normalised(commanded)
        mixture = MixtureSameFamily(
            Categorical(logits=logits), MultivariateNormal(means, scale_tril=tril)
        )
        return mixture.log_prob(offsets / self.offset_scale) - torch.log(self.offset_scale).sum()

    def parameters_in_metres(self, commanded: Tensor | np.ndarray) -> tuple[Tensor, Tensor, Tensor]:
        """The mixture of ``[B, T]`` m: ``(weights [B, K], means [B, K, T] m, scale_tril
        [B, K, T, T] m)`` (no gradient)."""
        d = torch.as_tensor(np.asarray(commanded, dtype=np.float32))
        if d.dim() != 2 or d.shape[1] != self.n_tendons or not bool(torch.isfinite(d).all()):
            raise ValueError(
                f"commanded: expected finite displacements [B, T={self.n_tendons}] m, "
                f"got {tuple(d.shape)}"
            )
        with torch.inference_mode():
            logits, means, tril = self.normalised(d.to(self.input_mean))
            scale = self.offset_scale
            return torch.softmax(logits, -1), means * scale, tril * scale[:, None]

    def sample_offsets(
        self, commanded: Tensor | np.ndarray, uniforms: np.ndarray, normals: np.ndarray
    ) -> np.ndarray:
        """Offsets ``[S, B, T]`` m of ``S`` samples at ``B`` commanded configurations, each
        sample ``s`` driven by one uniform ``uniforms[s]`` (which component) and one normal
        vector ``normals[s] [T]`` at every configuration.

        Sharing the random numbers along a path makes each sample one coherent realisation
        of the robot's actuation (the component is the inverse-CDF pick of ``uniforms[s]``
        under the local weights).
        """
        weights, means, tril = (x.double().numpy() for x in self.parameters_in_metres(commanded))
        u = np.asarray(uniforms, dtype=np.float64).reshape(-1, 1)  # [S, 1]
        z = np.asarray(normals, dtype=np.float64).reshape(len(u), 1, self.n_tendons)
        return _pick(weights[None], means[None], tril[None], u, z)

    def sample_each(
        self, commanded: Tensor | np.ndarray, uniforms: np.ndarray, normals: np.ndarray
    ) -> np.ndarray:
        """One offset ``[B, T]`` m per commanded configuration ``b``, from ``uniforms[b]`` and
        ``normals[b] [T]``."""
        weights, means, tril = (x.double().numpy() for x in self.parameters_in_metres(commanded))
        u = np.asarray(uniforms, dtype=np.float64).reshape(1, -1)  # [1, B]
        z = np.asarray(normals, dtype=np.float64).reshape(1, len(weights), self.n_tendons)
        return _pick(weights[None], means[None], tril[None], u, z)[0]

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``{format, version, config, state_dict}`` atomically; return the path."""
        payload = {
            "format": ACTUATION_FORMAT,
            "version": ACTUATION_FORMAT_VERSION,
            "config": self.config,
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
        }
        with atomic_open(path, "wb") as f:
            torch.save(payload, f)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ActuationMDN:
        """The network of a :meth:`save` file (eval mode)."""
        if not Path(path).is_file():
            raise FileNotFoundError(f"actuation model {path} does not exist")
        payload = torch.load(path, map_location="cpu", weights_only=True)
        if payload.get("format") != ACTUATION_FORMAT:
            raise ValueError(
                f"{path}: not an actuation model file (format {payload.get('format')!r})"
            )
        if payload.get("version") != ACTUATION_FORMAT_VERSION:
            raise ValueError(
                f"{path}: actuation format version {payload.get('version')!r}, "
                f"this code reads {ACTUATION_FORMAT_VERSION}"
            )
        net = cls(**payload["config"])
        net.load_state_dict(payload["state_dict"])
        return net.eval()


def _pick(
    weights: np.ndarray, means: np.ndarray, tril: np.ndarray, u: np.ndarray, z: np.ndarray
) -> np.ndarray:
    """``mu_k + L_k z`` with ``k`` the inverse-CDF pick of ``u`` under ``weights``.

    ``weights [1, B, K]``, ``means [1, B, K, T]``, ``tril [1, B, K, T, T]`` broadcast against
    ``u [S, B']`` and ``z [S, B', T]`` (``B'`` is ``B`` or 1); returns ``[S, B, T]``.
    """
    k = (u[..., None] > np.cumsum(weights, axis=-1)).sum(-1).clip(max=weights.shape[-1] - 1)
    b = np.broadcast_to(np.arange(k.shape[1])[None], k.shape)
    mean, factor = means[0][b, k], tril[0][b, k]  # [S, B, T], [S, B, T, T]
    return mean + np.einsum("sbij,sbj->sbi", factor, np.broadcast_to(z, mean.shape))


def offset_nll(model: ActuationMDN, commanded: Tensor, offsets: Tensor) -> Tensor:
    """Mean negative log-likelihood of ``offsets [B, T]`` m given ``commanded [B, T]`` m, in
    nats per sample with the offsets measured in millimetres (readable numbers: the density
    per m^T is ``T log 1000`` nats higher)."""
    return -(model.log_prob(commanded, offsets).mean() - model.n_tendons * math.log(1e3))
