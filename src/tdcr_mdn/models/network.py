"""The mixture density network: tendon displacements -> Gaussian mixture over the body.

A fully connected trunk feeds three heads: means (K x 3),
precision factors (K x 6, the upper triangle of U with an exponentiated diagonal) and
mixture logits (K). The network works in normalised coordinates: displacements are
standardised with training-set statistics and points are expressed as
``(x - output_mean) / output_scale`` (per axis). ``predict`` maps the mixture back to
metres, so millimetre spreads never become precisions of 1e3 inside the network.

Every constructor argument is a plain number, string, list or dict, so a checkpoint
(``config`` + ``state_dict``) rebuilds the network without pickled objects.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import Tensor, nn

from tdcr_mdn.io import atomic_open
from tdcr_mdn.models.mixture import GaussianMixture
from tdcr_mdn.robot.config import robot_config

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU,
    "silu": nn.SiLU,
    "gelu": nn.GELU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
}
NETWORK_FORMAT = "tdcr-mdn/network"
NETWORK_FORMAT_VERSION = 1
# URI schemes of MLflow-held models (tdcr_mdn.tracking.registry loads those)
MLFLOW_SCHEMES = ("models:/", "runs:/", "mlflow-artifacts:/")


def _vector(name: str, value: Sequence[float] | Tensor | np.ndarray | None, n: int, fill: float):
    if value is None:
        return torch.full((n,), fill, dtype=torch.float32)
    t = torch.as_tensor(np.asarray(value, dtype=np.float64), dtype=torch.float32).reshape(-1)
    if t.numel() != n:
        raise ValueError(f"{name}: expected {n} values, got {t.numel()}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}: must be finite, got {t.tolist()}")
    return t


def canonical_json(obj: Any) -> str:
    """Order-independent text form of a config, used to compare robot configs."""
    return json.dumps(obj, sort_keys=True, default=str)


class MixtureDensityNetwork(nn.Module):
    """MDN mapping ``[B, T]`` tendon displacements (m) to a K-component 3-D mixture.

    Args:
        n_tendons: number of tendons T (input size).
        n_components: number of mixture components K.
        width: hidden units per trunk layer.
        depth: number of hidden trunk layers (>= 1).
        activation: one of ``ACTIVATIONS``.
        input_mean, input_scale: ``[T]`` m, displacement standardisation.
        output_mean, output_scale: ``[3]`` m, point normalisation (per axis, scale > 0).
        robot_config: the robot the training data came from (kept in checkpoints).
        data_format_version: format version of the training data set.
    """

    def __init__(
        self,
        n_tendons: int,
        n_components: int,
        width: int = 128,
        depth: int = 3,
        activation: str = "silu",
        input_mean: Sequence[float] | None = None,
        input_scale: Sequence[float] | None = None,
        output_mean: Sequence[float] | None = None,
        output_scale: Sequence[float] | None = None,
        robot_config: Mapping[str, Any] | None = None,
        data_format_version: int | None = None,
    ) -> None:
        super().__init__()
        for name, value, low in (
            ("n_tendons", n_tendons, 1),
            ("n_components", n_components, 1),
            ("width", width, 1),
            ("depth", depth, 1),
        ):
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name}={value!r}: must be an integer >= {low}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation={activation!r}: allowed are {sorted(ACTIVATIONS)}")
        self.n_tendons = int(n_tendons)
        self.n_components = int(n_components)
        self.width = int(width)
        self.depth = int(depth)
        self.activation = activation
        # plain JSON types: checkpoints load with torch.load(weights_only=True)
        self.robot_config = _plain(robot_config) if robot_config is not None else None
        self.data_format_version = None if data_format_version is None else int(data_format_version)

        layers: list[nn.Module] = []
        size = self.n_tendons
        for _ in range(self.depth):
            layers += [nn.Linear(size, self.width), ACTIVATIONS[activation]()]
            size = self.width
        self.trunk = nn.Sequential(*layers)
        k = self.n_components
        self.means_head = nn.Linear(size, 3 * k)
        self.precision_head = nn.Linear(size, 6 * k)
        self.logits_head = nn.Linear(size, k)
        with torch.no_grad():
            # start every component as a unit sphere in normalised coordinates, weights equal
            self.precision_head.weight.mul_(0.1)
            self.precision_head.bias.zero_()
            self.logits_head.weight.mul_(0.1)
            self.logits_head.bias.zero_()

        out_scale = _vector("output_scale", output_scale, 3, 1.0)
        if not bool((out_scale > 0).all()):
            raise ValueError(f"output_scale: must be positive, got {out_scale.tolist()}")
        in_scale = _vector("input_scale", input_scale, self.n_tendons, 1.0)
        if not bool((in_scale > 0).all()):
            raise ValueError(f"input_scale: must be positive, got {in_scale.tolist()}")
        self.register_buffer("input_mean", _vector("input_mean", input_mean, self.n_tendons, 0.0))
        self.register_buffer("input_scale", in_scale)
        self.register_buffer("output_mean", _vector("output_mean", output_mean, 3, 0.0))
        self.register_buffer("output_scale", out_scale)

    # ------------------------------------------------------------------ config
    @property
    def config(self) -> dict[str, Any]:
        """Plain constructor arguments; ``MixtureDensityNetwork(**config)`` rebuilds it."""
        return {
            "n_tendons": self.n_tendons,
            "n_components": self.n_components,
            "width": self.width,
            "depth": self.depth,
            "activation": self.activation,
            "input_mean": self.input_mean.tolist(),
            "input_scale": self.input_scale.tolist(),
            "output_mean": self.output_mean.tolist(),
            "output_scale": self.output_scale.tolist(),
            "robot_config": self.robot_config,
            "data_format_version": self.data_format_version,
        }

    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def flops_per_config(self) -> int:
        """Multiply-adds x 2 of one forward pass (matrix products only)."""
        total, size = 0, self.n_tendons
        for _ in range(self.depth):
            total += 2 * size * self.width
            size = self.width
        return total + 2 * size * 10 * self.n_components

    # ------------------------------------------------------------------ forward
    def forward(self, normalised_displacements: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``[B, T]`` standardised displacements -> raw outputs in normalised coordinates.

        Returns:
            logits ``[B, K]``, means ``[B, K, 3]``, raw precision factors ``[B, K, 6]``
            (row-major upper triangle, diagonal as log values).
        """
        h = self.trunk(normalised_displacements)
        b, k = h.shape[0], self.n_components
        return (
            self.logits_head(h),
            self.means_head(h).view(b, k, 3),
            self.precision_head(h).view(b, k, 6),
        )

    def normalise_displacements(self, tendon_displacements: Tensor) -> Tensor:
        """``[B, T]`` m -> standardised displacements."""
        return (tendon_displacements - self.input_mean) / self.input_scale

    def normalise_points(self, points: Tensor) -> Tensor:
        """``[..., 3]`` m -> normalised coordinates."""
        return (points - self.output_mean) / self.output_scale

    def log_scale(self) -> Tensor:
        """``sum log output_scale``: NLL in metres = NLL normalised + this."""
        return torch.log(self.output_scale).sum()

    def normalised_mixture(self, tendon_displacements: Tensor) -> GaussianMixture:
        """``[B, T]`` m -> mixture in normalised coordinates (differentiable, unchecked)."""
        logits, means, raw = self(self.normalise_displacements(tendon_displacements))
        return GaussianMixture.from_logits(logits, means, raw)

    def mixture(self, tendon_displacements: Tensor) -> GaussianMixture:
        """``[B, T]`` m -> mixture in metres (differentiable, unchecked)."""
        gmm = self.normalised_mixture(tendon_displacements)
        return gmm.affine(self.output_scale, self.output_mean)

    def predict(self, tendon_displacements: Tensor | np.ndarray) -> GaussianMixture:
        """Predicted body distribution for ``[B, T]`` (or ``[T]``) displacements in metres.

        Returns a ``GaussianMixture`` in metres (float32, no gradient). Raises ValueError
        for the wrong tendon count or NaN/inf displacements.
        """
        d = tendon_displacements
        if not isinstance(d, Tensor):
            d = torch.as_tensor(np.asarray(d))
        if d.dim() == 1:
            d = d[None]
        if d.dim() != 2 or d.shape[1] != self.n_tendons:
            raise ValueError(
                f"tendon_displacements: expected shape [B, T={self.n_tendons}] in metres, "
                f"got {tuple(d.shape)}"
            )
        if not torch.is_floating_point(d):
            d = d.to(torch.float32)
        finite = torch.isfinite(d).all(dim=1)
        if not bool(finite.all()):
            bad = int((~finite).nonzero()[0, 0])
            raise ValueError(
                f"tendon_displacements: row {bad} is not finite ({d[bad].tolist()}); "
                "displacements must be finite numbers in metres"
            )
        d = d.to(self.input_mean)
        with torch.inference_mode():
            return self.mixture(d)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``{format, version, config, state_dict}`` atomically; return the path."""
        path = Path(path)
        payload = {
            "format": NETWORK_FORMAT,
            "version": NETWORK_FORMAT_VERSION,
            "config": self.config,
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
        }
        with atomic_open(path, "wb") as f:
            torch.save(payload, f)
        return path

    @classmethod
    def from_checkpoint_dict(cls, payload: Mapping[str, Any], source: str = "checkpoint"):
        """Rebuild from a ``save`` payload or a Lightning checkpoint of ``MDNModule``."""
        if payload.get("format") == NETWORK_FORMAT:
            if payload.get("version") != NETWORK_FORMAT_VERSION:
                raise ValueError(
                    f"{source}: network format version {payload.get('version')!r}, "
                    f"this code reads {NETWORK_FORMAT_VERSION}"
                )
            config, state = dict(payload["config"]), payload["state_dict"]
        elif "hyper_parameters" in payload and "state_dict" in payload:
            hp = payload["hyper_parameters"]
            if "network_config" not in hp:
                raise ValueError(f"{source}: Lightning checkpoint without network_config hparams")
            config = dict(hp["network_config"])
            prefix = "network."
            state = {
                k.removeprefix(prefix): v
                for k, v in payload["state_dict"].items()
                if k.startswith(prefix)
            }
        else:
            raise ValueError(
                f"{source}: neither a tdcr-mdn network file nor a Lightning MDN checkpoint "
                f"(keys {sorted(payload)[:8]})"
            )
        net = cls(**config)
        net.load_state_dict(state)
        net.eval()
        return net

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        *,
        n_components: int | None = None,
        n_tendons: int | None = None,
        robot_config: Mapping[str, Any] | None = None,
        map_location: str | torch.device = "cpu",
    ) -> MixtureDensityNetwork:
        """Load a trained network from a checkpoint file.

        Args:
            path: a ``.ckpt`` (Lightning) or ``.pt`` (``save``) file. MLflow URIs
                (``models:/``, ``runs:/``) load with ``tdcr_mdn.tracking.registry.load_network``.
            n_components, n_tendons, robot_config: when given, the checkpoint must match
                them, otherwise ValueError (catches a model of another K or robot).

        Returns the network in eval mode.
        """
        text = str(path)
        if text.startswith(MLFLOW_SCHEMES):
            raise ValueError(
                f"{text!r} is an MLflow URI: load it with "
                "tdcr_mdn.tracking.registry.load_network (this method reads files)"
            )
        if not Path(text).is_file():
            raise FileNotFoundError(f"model checkpoint {text} does not exist")
        payload = torch.load(text, map_location=map_location, weights_only=True)
        net = cls.from_checkpoint_dict(payload, source=text)
        net.check_compatible(
            n_components=n_components, n_tendons=n_tendons, robot_config=robot_config, source=text
        )
        return net

    def check_compatible(
        self,
        *,
        n_components: int | None = None,
        n_tendons: int | None = None,
        robot_config: Mapping[str, Any] | None = None,
        source: str = "model",
    ) -> None:
        """Raise ValueError unless the network has this K, tendon count and robot."""
        if n_components is not None and int(n_components) != self.n_components:
            raise ValueError(
                f"{source}: checkpoint has n_components={self.n_components}, "
                f"expected {int(n_components)}"
            )
        if n_tendons is not None and int(n_tendons) != self.n_tendons:
            raise ValueError(
                f"{source}: checkpoint has n_tendons={self.n_tendons}, expected {int(n_tendons)}"
            )
        if robot_config is not None:
            want, have = physical_robot(robot_config), physical_robot(self.robot_config)
            if canonical_json(want) != canonical_json(have):
                raise ValueError(
                    f"{source}: checkpoint was trained for another robot "
                    f"(robot_config {_diff_keys(have, want)} differ)"
                )


def physical_robot(config: Any) -> Any:
    """The robot a config describes, as ``RobotConfig.to_dict`` (SI units), so that spellings
    of one robot compare equal: the YAML form (``angle_deg``, ``turns``), the composed form
    with the schema's defaults filled in, and the SI form. A config that is no robot
    description (toy data names only its tendon count) is compared as it is."""
    plain = _plain(config)
    try:
        return robot_config(plain).to_dict()
    except (ValueError, TypeError):
        return plain


def _plain(obj: Any) -> Any:
    """Nested OmegaConf/numpy/tuple values -> plain dict, list, str, int, float, bool, None."""
    if isinstance(obj, DictConfig | ListConfig):
        obj = OmegaConf.to_container(obj, resolve=True)
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"robot_config: value of type {type(obj).__name__} is not plain data")


def _diff_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out: list[str] = []
        for key in sorted(set(a) | set(b)):
            out += _diff_keys(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if canonical_json(a) == canonical_json(b) else [prefix.rstrip(".") or "<root>"]
