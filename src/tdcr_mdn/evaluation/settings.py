"""The knobs of one evaluation: ``EvaluationSettings``, the schema of ``metrics:`` in
``conf/evaluate.yaml`` (registered as ``schema/metrics``).

Build it from a composed config with
``tdcr_mdn.config.build(EvaluationSettings, cfg.metrics, field="metrics")``: unknown keys
and values of the wrong type are refused there, bad values here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tdcr_mdn.evaluation.calibration import DEFAULT_LEVELS, check_levels

PHYSICS_BASELINES = ("constant_curvature", "cosserat")
_POSITIVE_INTEGERS = (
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
)


@dataclass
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
        latency_batch_sizes, latency_repeats: the latency measurement when no benchmark
            records are given (``tdcr_mdn.bench.mdn.measure_latency``).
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
    slice_axes: tuple[int, ...] = (0, 1)
    latency_batch_sizes: tuple[int, ...] = (1, 64)
    latency_repeats: int = 20
    seed: int = 0

    def __post_init__(self) -> None:
        try:
            self.levels = tuple(float(a) for a in check_levels(self.levels))
        except ValueError as err:
            raise ValueError(f"metrics.{err}") from None
        self.baselines = tuple(self.baselines)
        self.slice_axes = tuple(self.slice_axes)
        self.latency_batch_sizes = tuple(self.latency_batch_sizes)
        for name in _POSITIVE_INTEGERS:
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
            raise ValueError(
                f"metrics.slice_axes={list(self.slice_axes)!r}: expected two different tendons"
            )
        if not self.latency_batch_sizes or min(self.latency_batch_sizes) < 1:
            raise ValueError(
                f"metrics.latency_batch_sizes={list(self.latency_batch_sizes)!r}: "
                "expected sizes >= 1"
            )
        for name in ("tube_node_spacing", "oracle_reg_covar_mm2"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"metrics.{name}={value!r}: expected a positive number")

    @property
    def level_array(self) -> np.ndarray:
        """``[L]`` float64 HDR levels."""
        return np.asarray(self.levels, dtype=np.float64)
