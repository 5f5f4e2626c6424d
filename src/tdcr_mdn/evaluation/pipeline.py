"""One evaluation from start to end: a model and a split in, metrics, tables and figures out.

``evaluate_model`` computes on the configurations of a split (those with points):

- the model's density metrics (``DensityMetrics``): NLL per point and its spread over
  configurations, HDR coverage at every level and the calibration error, and shape
  accuracy against the true backbones when the split carries them;
- the oracle gap (``OracleComparison``) with the same K, in-sample and cross-fitted. EM
  on every point of every configuration would dominate the cost, so each configuration
  is first reduced to a seeded subsample of at most ``oracle_points`` points, and the
  model's NLL in the gap is taken on exactly that subsample;
- physics baselines as tube densities (``tube_baseline``): the constant-curvature model
  and the Cosserat rod without uncertainty, each a ``tube_mixture`` around its predicted
  backbone with the radius fitted by ``fit_tube_sigma`` on a seeded subsample of the
  training split; and the sweep's K = 1 model, all with the same metrics;
- the sweep table (``sweep_rows``): NLL, calibration and mode collapse of every K of a
  sweep on the same split;
- timing: the ``tdcr-bench mdn`` records when given, otherwise ``measure_latency``, a
  small latency measurement of the evaluated network (labelled ``inline_latency``).

Library code: arguments in, values out. The entry point ``tdcr-evaluate`` loads the
model and the split, logs to MLflow and writes the files.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import torch
from matplotlib.figure import Figure
from threadpoolctl import threadpool_limits

from tdcr_mdn.data import DataSplit
from tdcr_mdn.evaluation.baselines import TubeFit, fit_tube_sigma, tube_mixture
from tdcr_mdn.evaluation.calibration import (
    DEFAULT_LEVELS,
    calibration_error,
    check_levels,
    hdr_inside_counts,
)
from tdcr_mdn.evaluation.figures import (
    baseline_comparison,
    displacement_slice,
    mixture_samples_figure,
    nll_histogram,
    oracle_gap_scatter,
    reliability_diagram,
)
from tdcr_mdn.evaluation.mode_collapse import mode_collapse_statistics
from tdcr_mdn.evaluation.nll import NLLSummary, point_nll, summarize_nll
from tdcr_mdn.evaluation.oracle import OracleGap, OracleNLL, oracle_gap, oracle_nll
from tdcr_mdn.evaluation.shape import ShapeAccuracy, shape_accuracy
from tdcr_mdn.models import GaussianMixture, MixtureDensityNetwork

_MM = 1000.0
PHYSICS_BASELINES = ("constant_curvature", "cosserat")


# ---------------------------------------------------------------------- settings
@dataclass(frozen=True)
class EvaluationSettings:
    """Knobs of one evaluation (``conf/evaluate.yaml``, ``metrics:``).

    Attributes:
        levels: HDR levels, each strictly inside (0, 1).
        hdr_samples: mixture samples per configuration for the HDR thresholds.
        n_worst: worst configurations listed.
        oracle_points: at most this many points per configuration (seeded subsample)
            enter the oracle fits and the gap.
        oracle_n_init, oracle_max_iter, oracle_reg_covar_mm2: EM settings.
        shape_samples, shape_bins, shape_min_count: as ``shape_accuracy``.
        baselines: physics baselines to run (``constant_curvature``, ``cosserat``).
        tube_node_spacing: arc-length spacing of a tube's components, m.
        tube_fit_configurations: training configurations (seeded subsample) for the
            tube radius fit.
        tube_fit_points: points per training configuration in that fit.
        figure_samples: mixture samples per panel of the samples figure.
        slice_axes: the two tendons of the displacement-slice figure.
        latency_batch_sizes, latency_repeats: inline latency measurement.
        seed: seeds every subsample and sampler.
    """

    levels: tuple[float, ...] = tuple(float(a) for a in DEFAULT_LEVELS)
    hdr_samples: int = 2048
    n_worst: int = 5
    oracle_points: int = 1000
    oracle_n_init: int = 3
    oracle_max_iter: int = 500
    oracle_reg_covar_mm2: float = 1e-3
    shape_samples: int = 1024
    shape_bins: int = 20
    shape_min_count: int = 10
    baselines: tuple[str, ...] = PHYSICS_BASELINES
    tube_node_spacing: float = 1e-3
    tube_fit_configurations: int = 48
    tube_fit_points: int = 300
    figure_samples: int = 2000
    slice_axes: tuple[int, int] = (0, 1)
    latency_batch_sizes: tuple[int, ...] = (1, 64)
    latency_repeats: int = 20
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "levels", tuple(float(a) for a in check_levels(self.levels)))
        for name in (
            "hdr_samples",
            "n_worst",
            "oracle_points",
            "oracle_n_init",
            "oracle_max_iter",
            "shape_samples",
            "shape_bins",
            "shape_min_count",
            "tube_fit_configurations",
            "tube_fit_points",
            "figure_samples",
            "latency_repeats",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"metrics.{name}={value!r}: expected an integer >= 1")
        unknown = [b for b in self.baselines if b not in PHYSICS_BASELINES]
        if unknown:
            raise ValueError(
                f"metrics.baselines={list(self.baselines)!r}: unknown {unknown}, "
                f"allowed {list(PHYSICS_BASELINES)}"
            )
        if not (len(self.slice_axes) == 2 and self.slice_axes[0] != self.slice_axes[1]):
            raise ValueError(f"metrics.slice_axes={self.slice_axes!r}: expected two tendons")
        if not self.latency_batch_sizes or min(self.latency_batch_sizes) < 1:
            raise ValueError(
                f"metrics.latency_batch_sizes={self.latency_batch_sizes!r}: expected sizes >= 1"
            )
        for name in ("tube_node_spacing", "oracle_reg_covar_mm2"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"metrics.{name}={value!r}: expected a positive number")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> EvaluationSettings:
        """Settings from a plain mapping; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"metrics: unknown keys {unknown}, allowed {sorted(known)}")
        kwargs = dict(values)
        for name in ("levels", "baselines", "slice_axes", "latency_batch_sizes"):
            if name in kwargs:
                kwargs[name] = tuple(kwargs[name])
        return cls(**kwargs)

    @property
    def level_array(self) -> np.ndarray:
        return np.asarray(self.levels, dtype=np.float64)


# ---------------------------------------------------------------------- model and data
def check_model_matches_data(network: MixtureDensityNetwork, split: DataSplit) -> None:
    """Raise ValueError unless ``split`` has the model's tendon count and robot.

    The robot is compared only when both the split's ``meta.json`` and the checkpoint
    record one (imported captures may not).
    """
    if split.n_tendons != network.n_tendons:
        raise ValueError(
            f"data set {split.path}: n_tendons={split.n_tendons}, but the model was trained "
            f"with n_tendons={network.n_tendons}"
        )
    robot = split.meta.get("robot")
    if robot is not None and network.robot_config is not None:
        try:
            network.check_compatible(robot_config=robot, source="model")
        except ValueError as err:
            name = robot.get("name") if isinstance(robot, Mapping) else None
            trained = (network.robot_config or {}).get("name")
            raise ValueError(
                f"data set {split.path}: robot {name!r} differs from the model's robot "
                f"{trained!r}: {err}"
            ) from None


def split_clouds(split: DataSplit) -> tuple[np.ndarray, list[np.ndarray]]:
    """The configurations of ``split`` that have points and their clouds.

    Returns:
        ``(index [B] int64 into the split, clouds: B arrays [n_i, 3] float64 m)``.
    """
    index = np.flatnonzero(np.diff(split.offsets) > 0)
    if index.size == 0:
        raise ValueError(f"data set {split.path}: no configuration has any points")
    return index, [np.asarray(split.cloud(int(i)), dtype=np.float64) for i in index]


def subsample_clouds(clouds: Sequence[np.ndarray], max_points: int, seed: int) -> list[np.ndarray]:
    """At most ``max_points`` points of each cloud, without replacement; the
    subsample of configuration ``b`` depends on ``(seed, b)`` only."""
    out = []
    for b, cloud in enumerate(clouds):
        if len(cloud) <= max_points:
            out.append(cloud)
        else:
            rng = np.random.default_rng([int(seed), b])
            out.append(cloud[np.sort(rng.choice(len(cloud), size=max_points, replace=False))])
    return out


def predict_mixtures(
    network: MixtureDensityNetwork, displacements: np.ndarray, *, batch_size: int = 1024
) -> GaussianMixture:
    """``network.predict`` on ``[B, T]`` m in batches -> one float64 mixture of batch B."""
    d = torch.as_tensor(np.asarray(displacements, dtype=np.float32))
    parts = [
        network.predict(d[i : i + batch_size]).to_numpy() for i in range(0, len(d), batch_size)
    ]
    return GaussianMixture(
        log_weights=torch.from_numpy(np.concatenate([p["log_weights"] for p in parts])).double(),
        means=torch.from_numpy(np.concatenate([p["means"] for p in parts])).double(),
        precision_factors=torch.from_numpy(
            np.concatenate([p["precision_factors"] for p in parts])
        ).double(),
        validate=False,
    )


# ---------------------------------------------------------------------- density metrics
@dataclass(frozen=True)
class DensityMetrics:
    """Metrics of one density model on the clouds of a split (nats per point, metres).

    Attributes:
        nll: NLL summary over the configurations.
        levels: ``[L]``.
        coverage: ``[L]`` pooled HDR coverage.
        coverage_per_configuration: ``[B, L]``.
        calibration_error: mean |coverage - level| of the pooled curve.
        calibration_error_per_configuration: ``[B]``.
        shape: shape accuracy, or None without true backbones.
    """

    nll: NLLSummary
    levels: np.ndarray
    coverage: np.ndarray
    coverage_per_configuration: np.ndarray
    calibration_error: float
    calibration_error_per_configuration: np.ndarray
    shape: ShapeAccuracy | None

    def to_metrics(self) -> dict[str, float]:
        out = {**self.nll.to_metrics(), "calibration_error": self.calibration_error}
        if self.shape is not None:
            out.update(self.shape.to_metrics())
        return out


def density_metrics(
    gmm: GaussianMixture,
    clouds: Sequence[np.ndarray],
    settings: EvaluationSettings,
    *,
    backbones: np.ndarray | None = None,
) -> DensityMetrics:
    """NLL, HDR calibration and (with ``backbones [B, M, S, 3]`` or ``[B, S, 3]`` m)
    shape accuracy of a batch of ``B`` mixtures on ``B`` clouds ``[n_i, 3]`` m.

    NLL and coverage use every point; shape accuracy uses a seeded subsample of at most
    ``settings.shape_samples`` points per cloud."""
    levels = settings.level_array
    clouds = list(clouds)
    summary = summarize_nll(point_nll(gmm, clouds), n_worst=settings.n_worst)
    inside, n_points = hdr_inside_counts(
        gmm, clouds, levels, n_samples=settings.hdr_samples, seed=settings.seed
    )
    pooled = inside.sum(axis=0) / n_points.sum()
    per_config = inside / n_points[:, None]
    shape = None
    if backbones is not None:
        # The Chamfer and energy distances compare shape_samples samples with as many
        # captured points anyway; the subsample also bounds the captured cloud's own
        # centreline estimate (cloud_* floor), which otherwise dominates the cost.
        shape = shape_accuracy(
            gmm,
            subsample_clouds(clouds, settings.shape_samples, settings.seed + 1),
            backbones,
            n_samples=settings.shape_samples,
            n_bins=settings.shape_bins,
            min_count=settings.shape_min_count,
            seed=settings.seed,
        )
    return DensityMetrics(
        nll=summary,
        levels=levels,
        coverage=pooled,
        coverage_per_configuration=per_config,
        calibration_error=float(calibration_error(pooled, levels)),
        calibration_error_per_configuration=np.asarray(calibration_error(per_config, levels)),
        shape=shape,
    )


# ---------------------------------------------------------------------- oracle
@dataclass(frozen=True)
class OracleComparison:
    """The model against EM mixtures fitted to each configuration's own points.

    Attributes:
        n_components: K of both.
        points_per_configuration: ``[B]`` points used (a seeded subsample of at most
            ``EvaluationSettings.oracle_points``).
        model_nll: ``[B]`` the model's NLL on those points.
        oracle: in-sample and cross-fitted oracle NLL ``[B]``.
        in_sample, cross_fitted: ``model_nll - oracle`` gaps.
    """

    n_components: int
    points_per_configuration: np.ndarray
    model_nll: np.ndarray
    oracle: OracleNLL
    in_sample: OracleGap
    cross_fitted: OracleGap

    def to_metrics(self) -> dict[str, float]:
        return {
            "oracle/in_sample_nll": float(self.oracle.in_sample.mean()),
            "oracle/cross_fitted_nll": float(self.oracle.cross_fitted.mean()),
            "oracle/model_nll": float(self.model_nll.mean()),
            "oracle/converged_fraction": float(self.oracle.converged.mean()),
            "oracle/points_per_configuration": float(self.points_per_configuration.mean()),
            "oracle_gap/in_sample": self.in_sample.mean,
            "oracle_gap/in_sample_median": self.in_sample.median,
            "oracle_gap/cross_fitted": self.cross_fitted.mean,
            "oracle_gap/cross_fitted_median": self.cross_fitted.median,
        }


def oracle_comparison(
    gmm: GaussianMixture, clouds: Sequence[np.ndarray], settings: EvaluationSettings
) -> OracleComparison:
    """Oracle gap of ``gmm`` (batch B, K components) on ``B`` clouds ``[n_i, 3]`` m."""
    k = gmm.n_components
    sub = subsample_clouds(clouds, settings.oracle_points, settings.seed)
    model = np.array([float(v.mean()) for v in point_nll(gmm, sub)])
    # EM on [n, 3] arrays gains nothing from BLAS threads, and on a busy machine their
    # spin-waiting makes each fit ~20x slower: one thread for the sklearn fits.
    with threadpool_limits(limits=1):
        oracle = oracle_nll(
            sub,
            k,
            n_init=settings.oracle_n_init,
            reg_covar_mm2=settings.oracle_reg_covar_mm2,
            max_iter=settings.oracle_max_iter,
            seed=settings.seed,
        )
    return OracleComparison(
        n_components=k,
        points_per_configuration=np.array([len(c) for c in sub], dtype=np.int64),
        model_nll=model,
        oracle=oracle,
        in_sample=oracle_gap(model, oracle.in_sample),
        cross_fitted=oracle_gap(model, oracle.cross_fitted),
    )


# ---------------------------------------------------------------------- baselines
def physics_backbones(
    robot: Any, displacements: np.ndarray, model: str
) -> tuple[np.ndarray, np.ndarray]:
    """Backbones a deterministic physics model predicts for ``[B, T]`` displacements (m).

    Args:
        robot: a ``TendonRobot``.
        model: ``constant_curvature`` (``robot.constant_curvature``) or ``cosserat``
            (``robot.solve_displacements`` at the commanded displacements: the rod
            without hysteresis, i.e. ``uncertainty=none``).

    Returns:
        ``(backbones [B, S, 3] float64 m, ok [B] bool)``; rows that did not converge
        are False in ``ok`` (and NaN in ``backbones``).
    """
    d = np.asarray(displacements, dtype=np.float64)
    if model == "constant_curvature":
        positions = robot.constant_curvature(d)
    elif model == "cosserat":
        positions = robot.solve_displacements(d, check_limits=False).positions
    else:
        raise ValueError(f"model={model!r}: allowed {list(PHYSICS_BASELINES)}")
    out = positions.detach().cpu().numpy() if isinstance(positions, torch.Tensor) else positions
    out = np.asarray(out, dtype=np.float64)
    if out.ndim != 3 or out.shape[0] != len(d) or out.shape[2] != 3:
        raise ValueError(f"{model}: expected backbones [B={len(d)}, S, 3], got {out.shape}")
    ok = np.isfinite(out).all(axis=(1, 2))
    return out, ok


@dataclass(frozen=True)
class BaselineResult:
    """A physics baseline turned into a tube density.

    Attributes:
        name: ``constant_curvature`` or ``cosserat``.
        fit: the tube-radius fit on the training split.
        evaluated: ``[B]`` bool, configurations of the evaluated split it could predict
            (the metrics cover only those).
        metrics: density metrics on the evaluated configurations.
    """

    name: str
    fit: TubeFit
    evaluated: np.ndarray
    metrics: DensityMetrics


def training_subsample(
    train_split: DataSplit, n_configs: int, max_points: int, seed: int
) -> tuple[np.ndarray, list[np.ndarray]]:
    """A seeded subsample of a training split: ``(displacements [n, T] m, clouds)``."""
    index = np.flatnonzero(np.diff(train_split.offsets) > 0)
    if index.size == 0:
        raise ValueError(f"training split {train_split.path}: no configuration has any points")
    rng = np.random.default_rng([int(seed), 7])
    if index.size > n_configs:
        index = np.sort(rng.choice(index, size=n_configs, replace=False))
    clouds = subsample_clouds(
        [np.asarray(train_split.cloud(int(i)), dtype=np.float64) for i in index], max_points, seed
    )
    return np.asarray(train_split.configs[index], dtype=np.float64), clouds


def tube_baseline(
    name: str,
    robot: Any,
    *,
    train_displacements: np.ndarray,
    train_clouds: Sequence[np.ndarray],
    displacements: np.ndarray,
    clouds: Sequence[np.ndarray],
    settings: EvaluationSettings,
    backbones: np.ndarray | None = None,
) -> BaselineResult:
    """Fit the tube radius of a physics model on training clouds, evaluate it on ``clouds``.

    Args:
        name: ``constant_curvature`` or ``cosserat``.
        robot: a ``TendonRobot``.
        train_displacements: ``[n, T]`` m, with ``train_clouds`` their clouds.
        displacements: ``[B, T]`` m of the evaluated configurations, ``clouds`` theirs.
        backbones: true backbones of the evaluated configurations (shape metrics).
    """
    train_bb, train_ok = physics_backbones(robot, train_displacements, name)
    if not train_ok.any():
        raise ValueError(f"baseline {name}: no training configuration could be predicted")
    fit = fit_tube_sigma(
        train_bb[train_ok],
        [c for c, ok in zip(train_clouds, train_ok, strict=True) if ok],
        node_spacing=settings.tube_node_spacing,
        max_points_per_configuration=settings.tube_fit_points,
        seed=settings.seed,
    )
    test_bb, ok = physics_backbones(robot, displacements, name)
    if not ok.any():
        raise ValueError(f"baseline {name}: no evaluated configuration could be predicted")
    # Scored with nodes one sigma apart (never closer than the fit's): the tube's ripple is
    # then ~2 exp(-2 pi^2) ~ 1e-8, the same density with far fewer components to sum.
    spacing = max(settings.tube_node_spacing, fit.sigma)
    gmm = tube_mixture(test_bb[ok], fit.sigma, node_spacing=spacing)
    metrics = density_metrics(
        gmm,
        [c for c, good in zip(clouds, ok, strict=True) if good],
        settings,
        backbones=None if backbones is None else np.asarray(backbones)[ok],
    )
    return BaselineResult(name=name, fit=fit, evaluated=ok, metrics=metrics)


# ---------------------------------------------------------------------- sweep table
@dataclass(frozen=True)
class SweepModel:
    """One trained model of a sweep: its job name, network and what the sweep recorded."""

    job: str
    network: MixtureDensityNetwork
    record: Mapping[str, Any] = field(default_factory=dict)


def sweep_rows(
    models: Sequence[SweepModel],
    displacements: np.ndarray,
    clouds: Sequence[np.ndarray],
    settings: EvaluationSettings,
    *,
    dead_weight: float = 0.01,
) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """NLL, calibration and mode collapse of every model of a sweep on one split.

    Returns:
        ``(rows sorted by K, coverage curves {job: [L]})``; a row holds ``job``,
        ``n_components``, ``nll``, ``nll/config_median``, ``calibration_error``, the
        ``mode/*`` statistics of the predicted weights on this split, and the sweep's
        own ``val_nll``, ``collapsed`` and ``selected`` when it recorded them.
    """
    rows, curves = [], {}
    for model in sorted(models, key=lambda m: (m.network.n_components, m.job)):
        gmm = predict_mixtures(model.network, displacements)
        metrics = density_metrics(gmm, clouds, settings)
        row: dict[str, Any] = {
            "job": model.job,
            "n_components": model.network.n_components,
            "nll": metrics.nll.per_point,
            "nll/config_median": metrics.nll.median,
            "calibration_error": metrics.calibration_error,
            **mode_collapse_statistics(gmm.weights.numpy(), dead_weight=dead_weight),
        }
        for key in ("val_nll", "collapsed", "selected"):
            if key in model.record:
                row[key] = model.record[key]
        rows.append(row)
        curves[model.job] = metrics.coverage
    return rows, curves


# ---------------------------------------------------------------------- timing
def measure_latency(
    network: MixtureDensityNetwork,
    displacements: np.ndarray,
    *,
    batch_sizes: Sequence[int] = (1, 64),
    repeats: int = 20,
) -> list[dict[str, Any]]:
    """Median wall time of ``network.predict`` per batch size (CPU, this process).

    Returns one record per batch size, with the field names of ``tdcr-bench mdn``:
    ``case`` (``inline_latency``: measured here, not by the benchmark), ``path``
    (``predict``), ``batch``, ``us_per_config``, ``configs_per_s``, ``threads``.
    """
    d = np.asarray(displacements, dtype=np.float32)
    records = []
    for size in batch_sizes:
        rows = np.resize(np.arange(len(d)), int(size))
        batch = torch.from_numpy(d[rows])
        network.predict(batch)  # warm-up
        times = []
        for _ in range(int(repeats)):
            t0 = time.perf_counter()
            network.predict(batch)
            times.append(time.perf_counter() - t0)
        per = float(np.median(times)) / int(size)
        records.append(
            {
                "case": "inline_latency",
                "path": "predict",
                "batch": int(size),
                "us_per_config": per * 1e6,
                "configs_per_s": 1.0 / per,
                "threads": torch.get_num_threads(),
            }
        )
    return records


def timing_metrics(records: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Numeric fields of timing records as ``timing/<string fields>/b<batch>/<field>``
    (the naming of ``tdcr-bench``); booleans and non-finite values are left out."""
    out: dict[str, float] = {}
    for record in records:
        ids = [str(v) for v in record.values() if isinstance(v, str)]
        if "batch" in record:
            ids.append(f"b{record['batch']}")
        prefix = "/".join(["timing", *ids])
        for key, value in record.items():
            if key == "batch" or isinstance(value, bool) or not isinstance(value, int | float):
                continue
            if math.isfinite(value):
                out[f"{prefix}/{key}"] = float(value)
    return out


# ---------------------------------------------------------------------- the report
@dataclass
class EvaluationReport:
    """Everything one evaluation measured (see the module docstring).

    Attributes:
        n_components: K of the evaluated model.
        index: ``[B]`` evaluated configurations (indices into the split).
        displacements: ``[B, T]`` m.
        gmm: the model's predicted mixtures (float64, batch B).
        clouds: the ``B`` captured clouds ``[n_i, 3]`` m.
        model: the model's density metrics.
        oracle: the oracle comparison, or None when skipped.
        baselines: physics baselines by name.
        k1: density metrics of the sweep's K = 1 model, or None.
        sweep: per-K rows (``sweep_rows``) and ``sweep_coverage`` their curves.
        timing: timing records.
        skipped: what was not computed and why.
        settings: the settings used.
    """

    n_components: int
    index: np.ndarray
    displacements: np.ndarray
    gmm: GaussianMixture
    clouds: list[np.ndarray]
    model: DensityMetrics
    oracle: OracleComparison | None
    baselines: dict[str, BaselineResult]
    k1: DensityMetrics | None
    sweep: list[dict[str, Any]]
    sweep_coverage: dict[str, np.ndarray]
    timing: list[dict[str, Any]]
    skipped: dict[str, str]
    settings: EvaluationSettings

    # ------------------------------------------------------------------ flat metrics
    def metrics(self) -> dict[str, float]:
        """Every scalar, keys relative to the ``eval/`` prefix (``nll``, ``oracle_gap/...``,
        ``baseline/cosserat/nll``, ``baseline/k1/nll``, ``shape/tip_error``, ``timing/...``)."""
        out = dict(self.model.to_metrics())
        out["n_components"] = float(self.n_components)
        out["n_configurations"] = float(len(self.index))
        out["n_points"] = float(self.model.nll.n_points.sum())
        if self.oracle is not None:
            out.update(self.oracle.to_metrics())
        for name, base in self.baselines.items():
            out.update({f"baseline/{name}/{k}": v for k, v in base.metrics.to_metrics().items()})
            out[f"baseline/{name}/sigma"] = base.fit.sigma
            out[f"baseline/{name}/n_configurations"] = float(base.evaluated.sum())
        if self.k1 is not None:
            out.update({f"baseline/k1/{k}": v for k, v in self.k1.to_metrics().items()})
        out.update(timing_metrics(self.timing))
        return out

    def coverage_curves(self) -> dict[str, np.ndarray]:
        """Label -> ``[L]`` coverage of the model, the baselines and K = 1."""
        curves = {f"MDN K={self.n_components}": self.model.coverage}
        for name, base in self.baselines.items():
            curves[name] = base.metrics.coverage
        if self.k1 is not None:
            curves["MDN K=1"] = self.k1.coverage
        return curves

    # ------------------------------------------------------------------ tables
    def baseline_table(self) -> list[dict[str, Any]]:
        """One row per density model: NLL, calibration, shape (where it applies) and the
        NLL difference to the evaluated model on the same configurations."""

        def row(name: str, m: DensityMetrics, n: int, sigma: float | None) -> dict[str, Any]:
            r: dict[str, Any] = {
                "model": name,
                "n_configurations": n,
                "nll": m.nll.per_point,
                "nll/config_median": m.nll.median,
                "calibration_error": m.calibration_error,
                "tube_sigma_mm": None if sigma is None else sigma * _MM,
            }
            if m.shape is not None:
                for key in ("tip_error", "backbone_error", "chamfer", "energy"):
                    r[f"{key}_mm"] = float(getattr(m.shape, key).mean()) * _MM
            return r

        model_per_config = self.model.nll.per_configuration
        n_points = self.model.nll.n_points
        rows = [row(f"MDN K={self.n_components}", self.model, len(self.index), None)]
        rows[0]["nll_minus_mdn"] = 0.0
        if self.k1 is not None:
            rows.append(row("MDN K=1", self.k1, len(self.index), None))
            rows[-1]["nll_minus_mdn"] = self.k1.nll.per_point - self.model.nll.per_point
        for name, base in self.baselines.items():
            rows.append(row(name, base.metrics, int(base.evaluated.sum()), base.fit.sigma))
            ok = base.evaluated
            mdn_same = float((model_per_config[ok] * n_points[ok]).sum() / n_points[ok].sum())
            rows[-1]["nll_minus_mdn"] = base.metrics.nll.per_point - mdn_same
        if self.oracle is not None:
            rows.append(
                {
                    "model": f"oracle K={self.n_components} (cross-fitted, subsample)",
                    "n_configurations": len(self.index),
                    "nll": float(self.oracle.oracle.cross_fitted.mean()),
                    "nll_minus_mdn": -self.oracle.cross_fitted.mean,
                }
            )
        return rows

    def configuration_table(self) -> list[dict[str, Any]]:
        """One row per evaluated configuration (displacements in mm)."""
        rows = []
        for b, i in enumerate(self.index):
            r: dict[str, Any] = {
                "configuration": int(i),
                **{f"d{t}_mm": float(v) * _MM for t, v in enumerate(self.displacements[b])},
                "n_points": int(self.model.nll.n_points[b]),
                "nll": float(self.model.nll.per_configuration[b]),
                "calibration_error": float(self.model.calibration_error_per_configuration[b]),
            }
            if self.oracle is not None:
                r["oracle_in_sample_nll"] = float(self.oracle.oracle.in_sample[b])
                r["oracle_cross_fitted_nll"] = float(self.oracle.oracle.cross_fitted[b])
                r["oracle_gap_in_sample"] = float(self.oracle.in_sample.per_configuration[b])
                r["oracle_gap_cross_fitted"] = float(self.oracle.cross_fitted.per_configuration[b])
            if self.model.shape is not None:
                for key in ("tip_error", "backbone_error", "chamfer", "energy"):
                    r[f"{key}_mm"] = float(getattr(self.model.shape, key)[b]) * _MM
            rows.append(r)
        return rows

    def worst_configurations(self) -> list[dict[str, Any]]:
        """The ``n_worst`` highest-NLL configurations, worst first."""
        table = self.configuration_table()
        return [table[b] for b in self.model.nll.worst]

    def reliability_table(self) -> list[dict[str, Any]]:
        """Long format: ``level, coverage, model`` for every curve (incl. the sweep's K)."""
        curves = dict(self.coverage_curves())
        for job, cov in self.sweep_coverage.items():
            curves[f"sweep {job}"] = cov
        return [
            {"level": float(a), "coverage": float(c), "model": label}
            for label, cov in curves.items()
            for a, c in zip(self.model.levels, cov, strict=True)
        ]

    def tables(self) -> dict[str, list[dict[str, Any]]]:
        out = {
            "configurations": self.configuration_table(),
            "worst_configurations": self.worst_configurations(),
            "baselines": self.baseline_table(),
            "reliability": self.reliability_table(),
            "timing": list(self.timing),
        }
        if self.sweep:
            out["mode_collapse"] = list(self.sweep)
        return out

    def representative_configurations(self) -> dict[str, int]:
        """Positions (into the evaluated batch) of the best, median and worst NLL."""
        order = np.argsort(self.model.nll.per_configuration, kind="stable")
        return {
            "best": int(order[0]),
            "median": int(order[len(order) // 2]),
            "worst": int(order[-1]),
        }

    # ------------------------------------------------------------------ figures
    def figures(self) -> dict[str, Figure]:
        """Name -> figure: reliability diagram(s), NLL histogram, oracle-gap scatter,
        displacement slice, baseline comparison and the Fig. 5-style samples figure."""
        s = self.settings
        out: dict[str, Figure] = {}
        out["reliability"] = reliability_diagram(
            self.model.levels, self.coverage_curves(), title="HDR calibration (test split)"
        )
        if self.sweep_coverage:
            labels = {r["job"]: f"K={r['n_components']} ({r['job']})" for r in self.sweep}
            out["reliability_per_k"] = reliability_diagram(
                self.model.levels,
                {labels.get(job, job): cov for job, cov in self.sweep_coverage.items()},
                title="HDR calibration per K",
            )
        series = {f"MDN K={self.n_components}": self.model.nll.per_configuration}
        for name, base in self.baselines.items():
            series[name] = base.metrics.nll.per_configuration
        out["nll_histogram"] = nll_histogram(
            series, xlabel="NLL per point of a configuration (nats, m)"
        )
        if self.oracle is not None:
            out["oracle_gap"] = oracle_gap_scatter(
                self.oracle.oracle.cross_fitted, self.oracle.model_nll
            )
        n_tendons = self.displacements.shape[1]
        if n_tendons >= 2 and max(s.slice_axes) < n_tendons:
            out["displacement_slice"] = displacement_slice(
                self.displacements,
                {
                    "NLL per point (nats)": self.model.nll.per_configuration,
                    "calibration error": self.model.calibration_error_per_configuration,
                },
                axes=(int(s.slice_axes[0]), int(s.slice_axes[1])),
            )
        table = {r["model"]: r for r in self.baseline_table() if "calibration_error" in r}
        if len(table) > 1:
            metrics = ["nll", "calibration_error"]
            if all("tip_error_mm" in r for r in table.values()):
                metrics += ["tip_error_mm", "chamfer_mm"]
            out["baselines"] = baseline_comparison(table, metrics)
        picks = self.representative_configurations()
        out["samples_best_median_worst"] = mixture_samples_figure(
            self.gmm,
            self.clouds,
            list(picks.values()),
            n_samples=s.figure_samples,
            titles=[
                f"{label}: configuration {int(self.index[b])}, "
                f"NLL {self.model.nll.per_configuration[b]:.2f}"
                for label, b in picks.items()
            ],
            seed=s.seed,
        )
        return out

    # ------------------------------------------------------------------ headline
    def headline(self) -> dict[str, Any]:
        """The headline numbers as a small nested dict (DVC metrics file)."""
        m = self.metrics()
        out: dict[str, Any] = {
            "n_components": self.n_components,
            "n_configurations": len(self.index),
            "nll": m["nll"],
            "nll_config_median": m["nll/config_median"],
            "nll_config_p90": m["nll/config_p90"],
            "calibration_error": m["calibration_error"],
        }
        if self.oracle is not None:
            out["oracle_gap_in_sample"] = m["oracle_gap/in_sample"]
            out["oracle_gap_cross_fitted"] = m["oracle_gap/cross_fitted"]
        if self.model.shape is not None:
            for key in ("tip_error", "backbone_error", "chamfer", "energy"):
                out[f"{key}_mm"] = m[f"shape/{key}"] * _MM
        baselines = {}
        for name, base in self.baselines.items():
            baselines[name] = {
                "nll": base.metrics.nll.per_point,
                "calibration_error": base.metrics.calibration_error,
                "sigma_mm": base.fit.sigma * _MM,
            }
            if base.metrics.shape is not None:
                baselines[name]["tip_error_mm"] = float(base.metrics.shape.tip_error.mean()) * _MM
        if self.k1 is not None:
            baselines["k1"] = {
                "nll": self.k1.nll.per_point,
                "calibration_error": self.k1.calibration_error,
            }
        if baselines:
            out["baselines"] = baselines
        if self.sweep:
            out["per_k"] = {
                r["job"]: {
                    "n_components": r["n_components"],
                    "nll": r["nll"],
                    "calibration_error": r["calibration_error"],
                    "effective_k": r["mode/effective_k"],
                    "dead_fraction": r["mode/dead_fraction"],
                }
                for r in self.sweep
            }
        if self.timing:
            out["timing"] = {
                k.removeprefix("timing/"): v for k, v in timing_metrics(self.timing).items()
            }
        if self.skipped:
            out["skipped"] = dict(self.skipped)
        return out


def evaluate_model(
    network: MixtureDensityNetwork,
    split: DataSplit,
    *,
    settings: EvaluationSettings | None = None,
    train_split: DataSplit | None = None,
    robot: Any = None,
    sweep_models: Sequence[SweepModel] = (),
    timing: Sequence[Mapping[str, Any]] | None = None,
    oracle: bool = True,
    dead_weight: float = 0.01,
) -> EvaluationReport:
    """Evaluate ``network`` on every configuration of ``split`` that has points.

    Args:
        network: the model (its tendon count and robot must match the split).
        split: the evaluated split (e.g. ``data/default/test`` or an imported one).
        settings: knobs (default ``EvaluationSettings()``).
        train_split: training split for the baselines' tube radius (None: no physics
            baselines).
        robot: ``TendonRobot`` of the physics baselines (None: no physics baselines).
        sweep_models: the sweep's models, for the per-K table and the K = 1 baseline.
        timing: ``tdcr-bench mdn`` records; None measures the latency inline.
        oracle: compute the oracle gap.
        dead_weight: mean weight below which a component counts as dead.
    """
    settings = settings or EvaluationSettings()
    check_model_matches_data(network, split)
    skipped: dict[str, str] = {}
    index, clouds = split_clouds(split)
    if index.size < split.n_configs:
        skipped["empty_configurations"] = (
            f"{split.n_configs - index.size} configurations without points are left out"
        )
    displacements = np.asarray(split.configs[index], dtype=np.float64)
    backbones = None
    if split.backbones is not None:
        backbones = np.asarray(split.backbones[index], dtype=np.float64)
    else:
        skipped["shape"] = (
            f"{split.path} has no backbones.npy (source {split.meta.get('source')!r}): "
            "no true backbone, so no shape accuracy"
        )
    gmm = predict_mixtures(network, displacements)
    model = density_metrics(gmm, clouds, settings, backbones=backbones)

    comparison = None
    if oracle:
        small = [i for i, c in enumerate(clouds) if len(c) < 2 * gmm.n_components]
        if small:
            skipped["oracle"] = (
                f"configurations {[int(index[i]) for i in small[:5]]} have fewer than "
                f"2 K = {2 * gmm.n_components} points"
            )
        else:
            comparison = oracle_comparison(gmm, clouds, settings)
    else:
        skipped["oracle"] = "disabled (metrics.oracle=false)"

    baselines: dict[str, BaselineResult] = {}
    if robot is None or train_split is None:
        for name in settings.baselines:
            skipped[f"baseline/{name}"] = (
                "no robot given" if robot is None else "no training split to fit the tube radius"
            )
    elif settings.baselines:
        if train_split.n_tendons != network.n_tendons:
            raise ValueError(
                f"training split {train_split.path}: n_tendons={train_split.n_tendons}, the "
                f"model has n_tendons={network.n_tendons}"
            )
        train_d, train_clouds = training_subsample(
            train_split, settings.tube_fit_configurations, settings.tube_fit_points, settings.seed
        )
        for name in settings.baselines:
            if name == "constant_curvature" and not hasattr(robot, "constant_curvature"):
                skipped[f"baseline/{name}"] = "the robot has no constant_curvature model"
                continue
            try:
                baselines[name] = tube_baseline(
                    name,
                    robot,
                    train_displacements=train_d,
                    train_clouds=train_clouds,
                    displacements=displacements,
                    clouds=clouds,
                    settings=settings,
                    backbones=backbones,
                )
            except ValueError as err:  # e.g. displacements outside the robot's limits
                skipped[f"baseline/{name}"] = f"failed: {err}"

    k1 = None
    ones = [m for m in sweep_models if m.network.n_components == 1]
    if network.n_components == 1:
        skipped["baseline/k1"] = "the evaluated model is the K = 1 model"
    elif ones:
        k1_gmm = predict_mixtures(ones[0].network, displacements)
        k1 = density_metrics(k1_gmm, clouds, settings, backbones=backbones)
    elif sweep_models:
        skipped["baseline/k1"] = "the sweep has no K = 1 model"
    else:
        skipped["baseline/k1"] = "no sweep given"
    rows, curves = [], {}
    if sweep_models:
        rows, curves = sweep_rows(
            sweep_models, displacements, clouds, settings, dead_weight=dead_weight
        )
    else:
        skipped["mode_collapse"] = "no sweep given"
    if timing is None:
        timing_records = measure_latency(
            network,
            displacements,
            batch_sizes=settings.latency_batch_sizes,
            repeats=settings.latency_repeats,
        )
    else:
        timing_records = [dict(r) for r in timing]
    return EvaluationReport(
        n_components=network.n_components,
        index=index,
        displacements=displacements,
        gmm=gmm,
        clouds=clouds,
        model=model,
        oracle=comparison,
        baselines=baselines,
        k1=k1,
        sweep=rows,
        sweep_coverage=curves,
        timing=timing_records,
        skipped=skipped,
        settings=settings,
    )
