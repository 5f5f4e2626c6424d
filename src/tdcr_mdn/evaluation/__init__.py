"""How good the predicted shape distributions are: NLL, HDR calibration, oracle gap,
shape accuracy, physics baselines as densities, mode collapse, and their figures.

Library functions on mixtures (``tdcr_mdn.models.GaussianMixture``, metres) and
arrays; no configuration, tracking or file paths except ``save_figure``. Clouds of
captured points are a list of ``[n_i, 3]`` arrays or a padded ``[B, N, 3]`` array with
a boolean ``mask [B, N]``. NLL is in nats per point with coordinates in metres.
"""

from tdcr_mdn.evaluation._arrays import CloudSet
from tdcr_mdn.evaluation.baselines import (
    TubeFit,
    fit_tube_sigma,
    resample_polyline,
    tube_log_prob,
    tube_mixture,
)
from tdcr_mdn.evaluation.calibration import (
    DEFAULT_LEVELS,
    calibration_error,
    check_levels,
    hdr_coverage,
    hdr_coverage_per_configuration,
    hdr_inside_counts,
    hdr_thresholds,
)
from tdcr_mdn.evaluation.figures import (
    baseline_comparison,
    displacement_slice,
    mixture_samples_figure,
    nll_histogram,
    oracle_gap_scatter,
    reliability_diagram,
    save_figure,
)
from tdcr_mdn.evaluation.mode_collapse import mode_collapse_statistics, mode_collapse_table
from tdcr_mdn.evaluation.nll import NLLSummary, nll_summary, point_nll, summarize_nll
from tdcr_mdn.evaluation.oracle import (
    OracleFit,
    OracleGap,
    OracleNLL,
    fit_oracle_mixture,
    oracle_gap,
    oracle_nll,
)
from tdcr_mdn.evaluation.shape import (
    Centreline,
    ShapeAccuracy,
    ShapeError,
    binned_centreline,
    chamfer_distance,
    energy_distance,
    point_at_arc_length,
    project_onto_polyline,
    shape_accuracy,
    shape_error,
)

__all__ = [
    "DEFAULT_LEVELS",
    "Centreline",
    "CloudSet",
    "NLLSummary",
    "OracleFit",
    "OracleGap",
    "OracleNLL",
    "ShapeAccuracy",
    "ShapeError",
    "TubeFit",
    "baseline_comparison",
    "binned_centreline",
    "calibration_error",
    "chamfer_distance",
    "check_levels",
    "displacement_slice",
    "energy_distance",
    "fit_oracle_mixture",
    "fit_tube_sigma",
    "hdr_coverage",
    "hdr_coverage_per_configuration",
    "hdr_inside_counts",
    "hdr_thresholds",
    "mixture_samples_figure",
    "mode_collapse_statistics",
    "mode_collapse_table",
    "nll_histogram",
    "nll_summary",
    "oracle_gap",
    "oracle_gap_scatter",
    "oracle_nll",
    "point_at_arc_length",
    "point_nll",
    "project_onto_polyline",
    "reliability_diagram",
    "resample_polyline",
    "save_figure",
    "shape_accuracy",
    "shape_error",
    "summarize_nll",
    "tube_log_prob",
    "tube_mixture",
]
