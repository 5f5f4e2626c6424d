"""The robot's actuation uncertainty: a mixture density network over effective displacements.

A tendon-driven robot does not feel the commanded displacements ``d``: friction and slack
shift each tendon by an offset that depends on how it got there. Fitting the Cosserat body
to each capture (``tdcr_mdn.robot.inverse.fit_actuation``) gives one realised effective
displacement ``d_eff`` per capture; this network learns the conditional distribution of the
offsets ``delta = d_eff - d`` given ``d``:

    p(delta | d, m) = sum_k w_k(d) N(delta | mu_k(d) + beta(d) * m, L_k(d) L_k(d)^T)   [T-dim]

with ``L_k`` lower triangular, its diagonal exponentiated. ``m`` is the motion memory of
each tendon (:func:`motion_memory`): the state, in [-1, 1], of a play operator of half-width
``memory_width`` driven by the commanded displacements (+1: the tendon arrived being pulled,
-1: being released). Friction makes a tendon lag behind the way it last moved, which the
per-tendon gain ``beta(d)`` learns; with ``memory_width`` None the term is left out (captures
whose approach motion is unknown). Inputs are standardised with
training statistics and offsets divided by a per-tendon scale inside the network, so
sub-millimetre offsets are numbers of order one; :meth:`parameters` returns metres.

Pushed through the robot's kinematics, samples of ``d + delta`` are samples of the robot's
whole shape (``tdcr_mdn.planning.risk.RiskModel``). Checkpoints hold plain values only
(``weights_only=True``), like ``MixtureDensityNetwork``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

from tdcr_mdn.models.actuation_kernels import pick_offsets
from tdcr_mdn.models.limits import check_displacement_limits, robot_limits
from tdcr_mdn.models.network import ACTIVATIONS, _plain
from tdcr_mdn.models.torch_files import save_torch_file_atomically

ACTUATION_FORMAT = "tdcr-mdn/actuation"
ACTUATION_FORMAT_VERSION = 1
ENSEMBLE_FORMAT = "tdcr-mdn/actuation-ensemble"
ENSEMBLE_FORMAT_VERSION = 1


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
        memory_width: half-width of the motion memory's play operator, m (None: no memory).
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
        memory_width: float | None = None,
    ) -> None:
        super().__init__()
        if memory_width is not None and (
            isinstance(memory_width, bool)
            or not isinstance(memory_width, int | float | np.number)
            or not math.isfinite(memory_width)
            or not memory_width > 0
        ):
            raise ValueError(f"actuation.memory_width={memory_width!r}: must be > 0 m or null")
        self.memory_width = None if memory_width is None else float(memory_width)
        for name, value in (("n_tendons", n_tendons), ("n_components", n_components)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"actuation.{name}={value!r}: must be an integer >= 1")
        for name, value in (("width", width), ("depth", depth)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"actuation.{name}={value!r}: must be an integer >= 1")
        if not isinstance(activation, str) or activation not in ACTIVATIONS:
            raise ValueError(f"actuation.activation={activation!r}: allowed {sorted(ACTIVATIONS)}")
        self.n_tendons, self.n_components = int(n_tendons), int(n_components)
        self.width, self.depth, self.activation = int(width), int(depth), activation
        self.robot_config = _plain(robot_config) if robot_config is not None else None
        self._displacement_limits = robot_limits(self.robot_config, self.n_tendons)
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
        self.memory_head = nn.Linear(size, t) if self.memory_width is not None else None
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
            "memory_width": self.memory_width,
        }

    # ------------------------------------------------------------------ the mixture
    def normalised(self, commanded: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``[B, T]`` m -> ``(logits [B, K], means [B, K, T], scale_tril [B, K, T, T], gain
        [B, T])`` of the offsets divided by ``offset_scale`` (differentiable; the memory gain
        is zero without a memory)."""
        h = self.trunk((commanded - self.input_mean) / self.input_scale)
        b, k, t = h.shape[0], self.n_components, self.n_tendons
        raw = self.tril_head(h).view(b, k, -1)
        tril = raw.new_zeros(b, k, t, t)
        tril[..., self._rows, self._cols] = raw
        diagonal = torch.diagonal(tril, dim1=-2, dim2=-1)
        tril = tril - torch.diag_embed(diagonal) + torch.diag_embed(torch.exp(diagonal))
        gain = self.memory_head(h) if self.memory_head is not None else h.new_zeros(b, t)
        return self.logits_head(h), self.means_head(h).view(b, k, t), tril, gain

    def log_prob(
        self,
        commanded: Tensor,
        offsets: Tensor,
        memory: Tensor | None = None,
        observed: Tensor | None = None,
        noise: Tensor | np.ndarray | None = None,
    ) -> Tensor:
        """``log p(offsets | commanded, memory)``: ``[B, T]`` m, ``[B, T]`` m, ``[B, T]`` in
        [-1, 1] (None: no memory) -> ``[B]``, nats per m^T.

        ``observed [B, T]`` bool (None: every entry) gives the density of each row's
        observed entries alone (nats per m^n, n of them), the mixture's marginal over the
        others: a slack tendon's offset does not show in the cloud, so it is integrated
        out rather than filled in.

        ``noise [T, T]`` or ``[B, T, T]`` m^2 (None: none) is the covariance of each row's
        independent measurement error: the density is then that of the mixture convolved
        with it
        (every component's covariance plus ``noise``), the likelihood of offsets fitted to
        clouds whose fit has that error, while the mixture itself (what
        :meth:`sample_offsets` draws) stays the robot's."""
        logits, means, tril, gain = self.normalised(commanded)
        x = offsets / self.offset_scale - (0.0 if memory is None else gain * memory)
        log_scale = torch.log(self.offset_scale)
        if noise is not None:
            tril = self._convolved(tril, noise)
        if observed is None:
            mixture = MixtureSameFamily(
                Categorical(logits=logits), MultivariateNormal(means, scale_tril=tril)
            )
            return mixture.log_prob(x) - log_scale.sum()
        observed = torch.as_tensor(observed, dtype=torch.bool, device=x.device)
        if observed.shape != x.shape:
            raise ValueError(
                f"observed: expected shape {tuple(x.shape)}, got {tuple(observed.shape)}"
            )
        marginal = marginal_log_prob(logits, means, tril, x, observed)
        return marginal - (observed.to(x.dtype) * log_scale).sum(-1)

    def _convolved(self, tril: Tensor, noise: Tensor | np.ndarray) -> Tensor:
        """The Cholesky factor of ``L L^T + noise`` in the network's units (``noise [T, T]``
        or, one per row, ``[B, T, T]`` m^2, symmetric positive semi-definite)."""
        t, b = self.n_tendons, tril.shape[0]
        n = torch.as_tensor(noise).to(tril)
        if n.shape not in ((t, t), (b, t, t)) or not bool(torch.isfinite(n).all()):
            raise ValueError(
                f"noise: expected a finite [{t}, {t}] or [B={b}, {t}, {t}] covariance (m^2), "
                f"got {tuple(n.shape)}"
            )
        n = 0.5 * (n + n.transpose(-1, -2)) / torch.outer(self.offset_scale, self.offset_scale)
        n = n if n.dim() == 2 else n[:, None]  # the same for every component
        return torch.linalg.cholesky(tril @ tril.transpose(-1, -2) + n)

    def parameters_in_metres(
        self, commanded: Tensor | np.ndarray
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The mixture of ``[B, T]`` m: ``(weights [B, K], means [B, K, T] m, scale_tril
        [B, K, T, T] m, memory gain [B, T] m)`` (no gradient): the offset at memory ``m`` is
        the component's sample plus ``gain * m``. ValueError for a commanded configuration
        that is not finite or lies outside the robot's displacement limits."""
        d = torch.as_tensor(np.asarray(commanded, dtype=np.float32))
        if d.dim() != 2 or d.shape[1] != self.n_tendons:
            raise ValueError(
                f"commanded: expected finite displacements [B, T={self.n_tendons}] m, "
                f"got {tuple(d.shape)}"
            )
        # finite and inside the robot's limits (mm given as m is refused with a hint)
        check_displacement_limits(d, self._displacement_limits, "commanded")
        with torch.inference_mode():
            logits, means, tril, gain = self.normalised(d.to(self.input_mean))
            scale = self.offset_scale
            return torch.softmax(logits, -1), means * scale, tril * scale[:, None], gain * scale

    def sample_offsets(
        self,
        commanded: Tensor | np.ndarray,
        uniforms: np.ndarray,
        normals: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> np.ndarray:
        """Offsets ``[S, B, T]`` m of ``S`` samples at ``B`` commanded configurations, each
        sample ``s`` driven by one uniform ``uniforms[s]`` (which component) and one normal
        vector ``normals[s] [T]`` at every configuration, at the motion memory
        ``memory [S, B, T]`` (None: no memory term).

        Sharing the random numbers along a path makes each sample one coherent realisation
        of the robot's actuation (the component is the inverse-CDF pick of ``uniforms[s]``
        under the local weights).
        """
        weights, means, tril, gain = (
            x.double().numpy() for x in self.parameters_in_metres(commanded)
        )
        u = np.asarray(uniforms, dtype=np.float64).reshape(-1, 1)  # [S, 1]
        z = np.asarray(normals, dtype=np.float64).reshape(len(u), 1, self.n_tendons)
        out = pick_offsets(weights, means, tril, u, z)
        return out if memory is None else out + gain[None] * np.asarray(memory)

    def mean_offsets(
        self, commanded: Tensor | np.ndarray, memory: np.ndarray | None = None
    ) -> np.ndarray:
        """``[B, T]`` m: the mixture's mean offset at each commanded configuration, at the
        motion memory ``memory [B, T]`` (None: no memory term)."""
        weights, means, _, gain = (x.double().numpy() for x in self.parameters_in_metres(commanded))
        out = np.einsum("bk,bkt->bt", weights, means)
        return out if memory is None else out + gain * np.asarray(memory)

    def sample_each(
        self,
        commanded: Tensor | np.ndarray,
        uniforms: np.ndarray,
        normals: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> np.ndarray:
        """One offset ``[B, T]`` m per commanded configuration ``b``, from ``uniforms[b]``,
        ``normals[b] [T]`` and ``memory[b] [T]`` (None: no memory term)."""
        weights, means, tril, gain = (
            x.double().numpy() for x in self.parameters_in_metres(commanded)
        )
        u = np.asarray(uniforms, dtype=np.float64).reshape(1, -1)  # [1, B]
        z = np.asarray(normals, dtype=np.float64).reshape(1, len(weights), self.n_tendons)
        out = pick_offsets(weights, means, tril, u, z)[0]
        return out if memory is None else out + gain * np.asarray(memory)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``{format, version, config, state_dict}`` atomically; return the path."""
        payload = {
            "format": ACTUATION_FORMAT,
            "version": ACTUATION_FORMAT_VERSION,
            "config": self.config,
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
        }
        return save_torch_file_atomically(payload, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ActuationMDN:
        """The network of a :meth:`save` file (eval mode)."""
        payload = _read_payload(path)
        if payload.get("format") != ACTUATION_FORMAT:
            raise ValueError(
                f"{path}: not an actuation model file (format {payload.get('format')!r})"
            )
        if payload.get("version") != ACTUATION_FORMAT_VERSION:
            raise ValueError(
                f"{path}: actuation format version {payload.get('version')!r}, "
                f"this code reads {ACTUATION_FORMAT_VERSION}"
            )
        return _build_member(path, payload, "the model")


class ActuationEnsemble:
    """Actuation models that the captures cannot tell apart, used together.

    The captures do not determine everything: every approach move of the data protocol is
    longer than any plausible play, so the motion memory's width is not identified, and a
    finite data set leaves statistical doubt. The ensemble holds members trained on
    resamples of the captures with different memory widths; a risk estimate is made with
    each, and their spread is the model's own uncertainty.

    The members' spread does not hold how far their mean offsets are from the robot's:
    ``model_error`` is that error's covariance, measured on captures no member trained on
    (``tdcr_mdn.training.risk.model_error_covariance``), which risk intervals add.

    Args:
        members: the trained models (same tendons, same robot).
        support: ``[N, T]`` m, the commanded displacements of the captures they were
            trained on (the training support a planner stays in), or None (unknown).
        model_error: ``[T, T]`` m^2, the covariance of the error of the members' mean
            offset at a configuration (symmetric, positive semi-definite), or None
            (unknown: older files).
    """

    def __init__(
        self, members: Sequence[ActuationMDN], support: Any = None, model_error: Any = None
    ) -> None:
        members = list(members)
        if not members:
            raise ValueError("an actuation ensemble needs at least one member")
        if len({m.n_tendons for m in members}) != 1:
            raise ValueError("actuation ensemble: the members have different tendon counts")
        if len({json.dumps(m.robot_config, sort_keys=True) for m in members}) != 1:
            raise ValueError("actuation ensemble: the members were trained for different robots")
        self.members = [m.eval() for m in members]
        self.support = None
        if support is not None:
            d = np.asarray(support, dtype=np.float64)
            if d.ndim != 2 or d.shape[1] != self.n_tendons or not np.isfinite(d).all():
                raise ValueError(
                    f"actuation ensemble: support must be finite [N, {self.n_tendons}] m, "
                    f"got shape {d.shape}"
                )
            self.support = d
        self.model_error = None if model_error is None else _covariance(model_error, self.n_tendons)

    @property
    def n_tendons(self) -> int:
        return self.members[0].n_tendons

    @property
    def robot_config(self) -> dict[str, Any] | None:
        return self.members[0].robot_config

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write every member's plain config and weights atomically; return the path."""
        payload = {
            "format": ENSEMBLE_FORMAT,
            "version": ENSEMBLE_FORMAT_VERSION,
            "members": [
                {
                    "config": m.config,
                    "state_dict": {k: v.detach().cpu() for k, v in m.state_dict().items()},
                }
                for m in self.members
            ],
        }
        if self.support is not None:
            payload["support"] = torch.as_tensor(self.support)
        if self.model_error is not None:
            payload["model_error"] = torch.as_tensor(self.model_error)
        return save_torch_file_atomically(payload, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ActuationEnsemble:
        """An ensemble file, or a single model's file (an ensemble of one)."""
        payload = _read_payload(path)
        if payload.get("format") == ACTUATION_FORMAT:
            return cls([ActuationMDN.load(path)])
        if payload.get("format") != ENSEMBLE_FORMAT:
            raise ValueError(
                f"{path}: not an actuation model file (format {payload.get('format')!r})"
            )
        if payload.get("version") != ENSEMBLE_FORMAT_VERSION:
            raise ValueError(
                f"{path}: actuation ensemble version {payload.get('version')!r}, "
                f"this code reads {ENSEMBLE_FORMAT_VERSION}"
            )
        items = payload.get("members")
        if not isinstance(items, list) or not items:
            raise ValueError(f"{path}: an actuation ensemble file without members")
        members = [_build_member(path, item, f"member {i}") for i, item in enumerate(items)]
        support, error = payload.get("support"), payload.get("model_error")
        try:
            return cls(
                members,
                None if support is None else support.double().numpy(),
                None if error is None else error.double().numpy(),
            )
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None


def _covariance(value: Any, n: int) -> np.ndarray:
    """``value`` as a finite, symmetric, positive semi-definite ``[n, n]`` matrix (m^2)."""
    c = np.asarray(value, dtype=np.float64)
    if c.shape != (n, n) or not np.isfinite(c).all():
        raise ValueError(
            f"actuation ensemble: model_error must be finite [{n}, {n}] m^2, got {c.shape}"
        )
    scale = max(float(np.abs(c).max()), 1e-30)
    if not np.allclose(c, c.T, rtol=0, atol=1e-9 * scale):
        raise ValueError("actuation ensemble: model_error must be symmetric")
    if float(np.linalg.eigvalsh(0.5 * (c + c.T)).min()) < -1e-9 * scale:
        raise ValueError("actuation ensemble: model_error must be positive semi-definite")
    return 0.5 * (c + c.T)


def _read_payload(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The dict a :meth:`ActuationMDN.save` / :meth:`ActuationEnsemble.save` file holds;
    FileNotFoundError or ValueError naming ``path`` otherwise."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"actuation model {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated, not a torch file, unsafe pickle
        raise ValueError(
            f"{path}: not a readable actuation model file ({type(err).__name__}: {err})"
        ) from err
    if not isinstance(payload, dict):
        raise ValueError(
            f"{path}: not an actuation model file (holds a {type(payload).__name__}, "
            "expected the dict tdcr-train-risk writes)"
        )
    return payload


def _build_member(path: str | os.PathLike[str], item: Mapping[str, Any], what: str) -> Any:
    """``ActuationMDN(**config)`` with ``state_dict`` loaded; ValueError naming ``path``."""
    try:
        net = ActuationMDN(**item["config"])
        net.load_state_dict(item["state_dict"])
    except (KeyError, TypeError, RuntimeError, ValueError) as err:
        raise ValueError(
            f"{path}: {what} does not match this code's actuation model "
            f"({type(err).__name__}: {err})"
        ) from err
    return net.eval()


def motion_memory(commanded: np.ndarray, starts: np.ndarray, width: float) -> np.ndarray:
    """The motion memory ``[..., T]`` in [-1, 1] after a straight commanded move from
    ``starts`` to ``commanded`` (m): ``clip((commanded - starts) / width, -1, 1)``, the
    state of a play operator of half-width ``width`` that was centred at the start."""
    return np.clip((np.asarray(commanded) - np.asarray(starts)) / float(width), -1.0, 1.0)


def advance_memory(
    memory: np.ndarray, before: np.ndarray, after: np.ndarray, width: float
) -> np.ndarray:
    """The motion memory after a commanded move from ``before`` to ``after`` (m), from
    ``memory`` before it: a play operator, ``y = clip(y, d - w, d + w)`` with
    ``memory = (d - y) / w``."""
    y = np.asarray(before) - width * np.asarray(memory)
    y = np.clip(y, np.asarray(after) - width, np.asarray(after) + width)
    return (np.asarray(after) - y) / width


def marginal_log_prob(
    logits: Tensor, means: Tensor, tril: Tensor, x: Tensor, observed: Tensor
) -> Tensor:
    """``[B]``: the log-density of each row's observed entries of ``x [B, T]`` under the
    marginal of the full-covariance mixture ``(logits [B, K], means [B, K, T], scale_tril
    [B, K, T, T])`` over them (covariance ``L[o] L[o]^T`` for the observed indices ``o``);
    0 for a row with nothing observed. Rows are grouped by their pattern of observed
    entries (at most 2^T groups)."""
    out = x.new_zeros(x.shape[0])
    patterns, inverse = torch.unique(observed, dim=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        if not bool(pattern.any()):
            continue
        rows = torch.nonzero(inverse == p).squeeze(1)
        if bool(pattern.all()):
            normal = MultivariateNormal(means[rows], scale_tril=tril[rows])
        else:
            index = torch.nonzero(pattern).squeeze(1)
            factor = tril[rows][..., index, :]  # [r, K, o, T]
            normal = MultivariateNormal(
                means[rows][..., index], covariance_matrix=factor @ factor.transpose(-1, -2)
            )
        mixture = MixtureSameFamily(Categorical(logits=logits[rows]), normal)
        out = out.index_put((rows,), mixture.log_prob(x[rows][:, pattern]))
    return out


def offset_nll(
    model: ActuationMDN,
    commanded: Tensor,
    offsets: Tensor,
    memory: Tensor | None = None,
    observed: Tensor | None = None,
    noise: Tensor | np.ndarray | None = None,
) -> Tensor:
    """Mean negative log-likelihood of ``offsets [B, T]`` m given ``commanded [B, T]`` m, in
    nats per sample with the offsets measured in millimetres (readable numbers: the density
    per m^n is ``n log 1000`` nats higher, n the entries observed; ``observed [B, T]`` bool,
    None: every entry; ``noise [T, T]`` or ``[B, T, T]`` m^2, the offsets' measurement error,
    None: none; see
    :meth:`ActuationMDN.log_prob`)."""
    log_prob = model.log_prob(commanded, offsets, memory, observed, noise)
    n = model.n_tendons if observed is None else observed.sum(-1).to(log_prob.dtype)
    return -(log_prob - n * math.log(1e3)).mean()
