"""Evaluation figures: drawn from the given data, saved atomically, bad input rejected."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from tdcr_mdn.evaluation import (
    DEFAULT_LEVELS,
    EvaluationReport,
    baseline_comparison,
    displacement_slice,
    mixture_samples_figure,
    nll_histogram,
    oracle_gap_scatter,
    reliability_diagram,
    report_figures,
    save_figure,
)
from tests.helpers.figures import bad_unit_labels, clipped_texts, overlapping_texts


def test_reliability_diagram_one_curve_per_k(tmp_path):
    curves = {f"K={k}": np.clip(DEFAULT_LEVELS + 0.02 * k, 0, 1) for k in (1, 2, 3)}
    fig = reliability_diagram(DEFAULT_LEVELS, curves)
    assert isinstance(fig, Figure)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 4  # diagonal + three curves
    np.testing.assert_allclose(lines[2].get_ydata(), curves["K=2"])
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "K=1 (err 0.020)" in labels
    path = save_figure(fig, tmp_path / "reliability.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = save_figure(fig, tmp_path / "reliability.svg")
    assert b"<svg" in svg.read_bytes()[:500]


def test_other_figures_draw_their_data():
    rng = np.random.default_rng(0)
    nll = rng.normal(size=40)
    fig = nll_histogram({"MDN": nll, "tube": nll + 1})
    assert sum(p.get_height() for p in fig.axes[0].patches) == 80
    fig = oracle_gap_scatter(nll - 0.3, nll)
    assert "mean 0.300" in fig.axes[0].get_title()
    assert fig.axes[0].collections[0].get_offsets().shape == (40, 2)
    configs = rng.uniform(0, 0.01, size=(40, 4))
    fig = displacement_slice(configs, {"nll": nll, "calibration": np.abs(nll)}, axes=(1, 3))
    plots = [ax for ax in fig.axes if ax.get_xlabel()]
    assert len(plots) == 2
    np.testing.assert_allclose(plots[0].collections[0].get_offsets()[:, 1], configs[:, 3] * 1e3)
    table = {"MDN K=3": {"nll": -9.0, "tip": 1e-3}, "CC tube": {"nll": -6.0, "tip": 4e-3}}
    fig = baseline_comparison(table)
    assert [ax.get_title() for ax in fig.axes] == ["nll", "tip"]
    assert [p.get_height() for p in fig.axes[0].patches] == [-9.0, -6.0]


def test_mixture_samples_figure(random_mixture, generator, tmp_path):
    gmm = random_mixture(4, 3, seed=1)
    clouds = list(gmm.sample(300, generator=generator(2)).numpy())
    fig = mixture_samples_figure(gmm, clouds, [0, 3], n_samples=200, titles=["best", "worst"])
    assert [ax.name for ax in fig.axes] == ["3d", "3d"]
    assert [ax.get_title() for ax in fig.axes] == ["best", "worst"]
    save_figure(fig, tmp_path / "fig5.png")
    titles = [f"{label}: configuration 123, NLL -9.61" for label in ("best", "median", "worst")]
    fig = mixture_samples_figure(gmm, clouds, [0, 1, 3], n_samples=200, titles=titles)
    assert (overlapping_texts(fig), clipped_texts(fig), bad_unit_labels(fig)) == ([], [], [])
    with pytest.raises(ValueError, match="indices"):
        mixture_samples_figure(gmm, clouds, [4])
    with pytest.raises(ValueError, match="titles"):
        mixture_samples_figure(gmm, clouds, [0], titles=["a", "b"])


def test_oracle_gap_has_units_and_a_robust_colour_scale():
    """One configuration 3 nats/point worse than the rest does not flatten the colours of the
    others: the scale spans the gaps' 2-98 percentiles and the colour bar marks the beyond."""
    rng = np.random.default_rng(1)
    oracle = rng.normal(-9.7, 0.1, size=80)
    gap = np.abs(rng.normal(0.1, 0.05, size=80))
    gap[0] = 3.0
    fig = oracle_gap_scatter(oracle, oracle + gap)
    points = fig.axes[0].collections[0]
    lo, hi = points.get_clim()
    assert (lo, hi) == pytest.approx(tuple(np.percentile(gap, [2, 98])))
    assert hi < 1.0 < gap.max()
    colorbar = fig.axes[1]
    assert colorbar.get_ylabel() == "gap = model - oracle NLL [nats/point]"
    assert points.colorbar.extend == "both"
    assert "nats/point" in fig.axes[0].get_title()
    assert fig.axes[0].get_xlabel().endswith("[nats/point, m]")
    assert bad_unit_labels(fig) == []
    # the axes still hold every point, the outlier too
    assert fig.axes[0].get_ylim()[1] >= (oracle + gap).max()


def test_figure_bad_input():
    with pytest.raises(ValueError, match="coverages"):
        reliability_diagram(DEFAULT_LEVELS, {"K=1": DEFAULT_LEVELS[:-1]})
    with pytest.raises(ValueError, match="levels"):
        reliability_diagram([0.5, 1.0], {"K=1": [0.5, 1.0]})
    with pytest.raises(ValueError, match="model_nll"):
        oracle_gap_scatter(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="axes"):
        displacement_slice(np.zeros((3, 4)), {"nll": np.zeros(3)}, axes=(0, 4))
    with pytest.raises(ValueError, match="no value"):
        baseline_comparison({"a": {"nll": 1.0}, "b": {"tip": 1.0}}, metrics=["nll"])


def test_every_figure(report: EvaluationReport) -> None:
    figures = report_figures(report)
    assert set(figures) == {
        "reliability",
        "reliability_per_k",
        "nll_histogram",
        "oracle_gap",
        "displacement_slice",
        "baselines",
        "samples_best_median_worst",
    }
    for name, fig in figures.items():
        assert bad_unit_labels(fig) == [], name
        assert clipped_texts(fig) == [], name
        assert overlapping_texts(fig) == [], name
    picks = report.representative_configurations()
    per_config = report.model.nll.per_configuration
    assert per_config[picks["best"]] == per_config.min()
    assert per_config[picks["worst"]] == per_config.max()
