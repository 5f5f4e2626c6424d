"""Tendon hysteresis: play operators, direction dependence, sampling independence, configs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hydra.errors import ConfigCompositionException

from tdcr_mdn.config import build
from tdcr_mdn.sim.hysteresis import (
    HysteresisConfig,
    TendonHysteresis,
    effective_displacements,
    straight_path,
)
from tests.helpers.configs import compose_config

PLAY = HysteresisConfig(
    name="test",
    play_half_widths=(1e-4, 3e-4),
    play_weights=(0.5, 0.3),
    direct_weight=0.2,
    initial_state="centred",
)


def _shipped(name: str) -> HysteresisConfig:
    """``conf/uncertainty/<name>.yaml`` as composed by the command lines."""
    cfg = compose_config("simulate", f"uncertainty={name}")
    return build(HysteresisConfig, cfg.uncertainty, field="uncertainty")


def test_single_play_operator_follows_backlash() -> None:
    cfg = HysteresisConfig(play_half_widths=(1e-3,), play_weights=(1.0,), direct_weight=0.0)
    hyst = TendonHysteresis(cfg, n_tendons=1)
    hyst.reset(np.zeros((1, 1)))
    up = np.linspace(0, 5e-3, 51)
    down = np.linspace(5e-3, 2e-3, 31)
    outputs = []
    for d in (*up, *down):
        outputs.append(hyst.drive(np.full((1, 1, 1), d))[0, 0, 0])
    outputs = np.array(outputs)
    # Up: output stays at 0 until the input has taken up the 1 mm play, then lags by 1 mm.
    np.testing.assert_allclose(outputs[:11], 0.0, atol=1e-15)
    np.testing.assert_allclose(outputs[11:51], up[11:] - 1e-3, atol=1e-15)
    # Reversal: the output holds at 4 mm until the input has come back 2 mm, then leads by 1 mm.
    np.testing.assert_allclose(outputs[51:71], 4e-3, atol=1e-15)
    np.testing.assert_allclose(outputs[72:], down[21:] + 1e-3, atol=1e-15)


def test_direction_of_approach_sets_the_offset() -> None:
    target = np.full((2, 4), 0.02)
    start = np.stack([np.full(4, 0.0), np.full(4, 0.04)])  # from below, from above
    d_eff = effective_displacements(PLAY, start, target, np.random.default_rng(0), step=5e-5)
    lag = 0.5 * 1e-4 + 0.3 * 3e-4
    np.testing.assert_allclose(d_eff[0], 0.02 - lag, atol=1e-15)
    np.testing.assert_allclose(d_eff[1], 0.02 + lag, atol=1e-15)
    np.testing.assert_allclose(d_eff[1] - d_eff[0], PLAY.direction_gap(4), atol=1e-15)


def test_straight_move_result_does_not_depend_on_sampling() -> None:
    rng = np.random.default_rng(3)
    start, target = rng.uniform(-0.01, 0.04, (64, 4)), rng.uniform(-0.01, 0.04, (64, 4))
    cfg = dataclasses.replace(PLAY, initial_state="random")
    results = []
    for step in (1e-3, 1e-5):
        hyst = TendonHysteresis(cfg, 4)
        hyst.reset(start, np.random.default_rng(1))
        hyst.drive(straight_path(start, target, step))
        results.append(hyst.effective(target))
    np.testing.assert_allclose(results[0], results[1], atol=1e-15)
    # ... and stays within the play band around the target.
    assert np.all(np.abs(results[0] - target) <= 0.5 * 1e-4 + 0.3 * 3e-4 + 1e-15)


def test_short_move_keeps_random_initial_state() -> None:
    cfg = HysteresisConfig(
        play_half_widths=(1e-3,), play_weights=(1.0,), direct_weight=0.0, initial_state="random"
    )
    start = np.zeros((2000, 1))
    d1 = effective_displacements(cfg, start, start + 1e-4, np.random.default_rng(0), step=1e-5)
    d2 = effective_displacements(cfg, start, start + 1e-4, np.random.default_rng(1), step=1e-5)
    assert not np.allclose(d1, d2)  # the unknown history shows through
    assert d1.min() >= 1e-4 - 1e-3 - 1e-15 and d1.max() <= 1e-3 + 1e-15
    # The move takes up 0.1 mm of the 2 mm band: the 5 % of states below it are pushed along.
    assert abs(np.mean(d1 == 1e-4 - 1e-3) - 0.05) < 0.015


def test_none_is_deterministic_and_noise_has_its_std() -> None:
    none = _shipped("none")
    assert none.deterministic
    rng = np.random.default_rng(0)
    target = rng.uniform(-0.01, 0.04, (10, 4))
    for start in (target * 0, target + 0.01, rng.uniform(-0.01, 0.04, (10, 4))):
        np.testing.assert_array_equal(
            effective_displacements(none, start, target, rng, 1e-4), target
        )
    noisy = HysteresisConfig(trial_noise_std=2e-5)
    assert not noisy.deterministic
    d = effective_displacements(
        noisy, target[:1].repeat(5000, 0), target[:1].repeat(5000, 0), rng, 1e-4
    )
    assert abs((d - target[:1]).std() - 2e-5) < 1e-6


def test_shipped_hysteresis_config() -> None:
    cfg = _shipped("hysteresis")
    assert not cfg.deterministic
    gap = cfg.direction_gap(4)
    assert gap.shape == (4,) and np.all((gap > 1e-4) & (gap < 1e-3))  # tenths of a millimetre
    with pytest.raises(ValueError, match="tendon_scale has 4 entries for a robot with 3"):
        cfg.half_widths(3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"play_half_widths": (1e-4,), "play_weights": (0.5, 0.5), "direct_weight": 0.0}, "match"),
        ({"play_half_widths": (1e-4,), "play_weights": (0.5,)}, "must be 1"),
        ({"play_half_widths": (-1e-4,), "play_weights": (0.5,), "direct_weight": 0.5}, ">= 0 m"),
        ({"trial_noise_std": -1.0}, "trial_noise_std"),
        ({"initial_state": "sideways"}, "initial_state"),
    ],
)
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        HysteresisConfig(**kwargs)


def test_schema_rejects_unknown_key_and_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"unknown keys \['play_width'\]"):
        build(HysteresisConfig, {"play_width": 1e-4}, field="uncertainty")
    hyst = TendonHysteresis(PLAY, 4)
    with pytest.raises(ValueError, match="before reset"):
        hyst.drive(np.zeros((1, 2, 4)))
    with pytest.raises(ValueError, match=r"start has shape \(3,\)"):
        hyst.reset(np.zeros(3))
    hyst.reset(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        hyst.drive(np.full((2, 3, 4), np.nan))


def test_schema_names_the_field_of_a_wrong_type() -> None:
    with pytest.raises(ValueError, match=r"uncertainty\.trial_noise_std: .*'loud'"):
        build(HysteresisConfig, {"trial_noise_std": "loud"}, field="uncertainty")
    with pytest.raises(ValueError, match=r"uncertainty\.play_weights\[1\]: .*'x'"):
        build(HysteresisConfig, {"play_weights": [0.5, "x"]}, field="uncertainty")


def test_composing_a_misspelt_key_fails_naming_it() -> None:
    with pytest.raises(ConfigCompositionException, match=r"uncertainty\.play_width"):
        compose_config("simulate", "uncertainty.play_width=1e-4")
    with pytest.raises(ConfigCompositionException, match=r"uncertainty\.direct_weight"):
        compose_config("simulate", "uncertainty.direct_weight=heavy")
