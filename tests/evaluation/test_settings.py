"""EvaluationSettings: the metrics schema, built from plain mappings and composed configs."""

from __future__ import annotations

import pytest

from tdcr_mdn.config import build
from tdcr_mdn.evaluation import EvaluationSettings
from tests.helpers.configs import compose_config


def test_settings_reject_bad_levels_and_keys() -> None:
    with pytest.raises(ValueError, match="levels"):
        EvaluationSettings(levels=(0.0, 0.5))
    with pytest.raises(ValueError, match="levels"):
        build(EvaluationSettings, {"levels": [0.5, 1.2]}, field="metrics")
    with pytest.raises(ValueError, match="unknown keys"):
        build(EvaluationSettings, {"hdr_sample": 10}, field="metrics")
    with pytest.raises(ValueError, match="baselines"):
        EvaluationSettings(baselines=("kinematic",))
    with pytest.raises(ValueError, match="oracle_points"):
        EvaluationSettings(oracle_points=0)


def test_lists_become_tuples_and_other_bad_values_name_the_field() -> None:
    settings = build(
        EvaluationSettings, {"levels": [0.5, 0.9], "slice_axes": [1, 2]}, field="metrics"
    )
    assert settings.levels == (0.5, 0.9) and settings.slice_axes == (1, 2)
    assert settings.level_array.dtype.name == "float64"
    with pytest.raises(ValueError, match=r"metrics\.slice_axes"):
        EvaluationSettings(slice_axes=(0, 1, 2))
    with pytest.raises(ValueError, match=r"metrics\.latency_batch_sizes"):
        EvaluationSettings(latency_batch_sizes=(0,))
    with pytest.raises(ValueError, match=r"metrics\.tube_node_spacing"):
        EvaluationSettings(tube_node_spacing=-1.0)
    with pytest.raises(ValueError, match=r"metrics\.hdr_samples"):
        build(EvaluationSettings, {"hdr_samples": "many"}, field="metrics")


def test_the_evaluate_config_builds_its_settings() -> None:
    cfg = compose_config("evaluate", "seed=3", "metrics.baselines=[cosserat]")
    settings = build(EvaluationSettings, cfg.metrics, field="metrics")
    assert settings.seed == 3 and settings.baselines == ("cosserat",)
    assert len(settings.levels) == 19
