"""Training the offset network: a slack tendon's offset is not observed, so what the fit
wrote there must not change the model; the error of the trained means, measured on
held-out configurations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tdcr_mdn.training.risk import (
    ActuationTrainSettings,
    FittedCaptures,
    _validation_mask,
    group_mean_covariance,
    model_error_covariance,
    train_actuation,
    train_member,
)


def _fitted(unobserved: float) -> FittedCaptures:
    rng = np.random.default_rng(0)
    n_configs, n_trials, t = 30, 4, 4
    config = np.repeat(np.arange(n_configs), n_trials)
    commanded = rng.uniform(-0.01, 0.04, (n_configs, t))[config]
    taut = rng.random((len(config), t)) > 0.25
    offsets = rng.normal(0.0, 2e-4, (len(config), t))
    effective = commanded + np.where(taut, offsets, unobserved)
    return FittedCaptures(
        config=config,
        trial=np.tile(np.arange(n_trials), n_configs),
        commanded=commanded,
        effective=effective,
        residual_rms=np.full(len(config), 5e-4),
        converged=np.ones(len(config), dtype=bool),
        taut=taut,
        starts=commanded + rng.uniform(-0.01, 0.01, commanded.shape),
    )


def test_the_offsets_of_slack_tendons_do_not_change_the_model() -> None:
    settings = ActuationTrainSettings(n_components=2, width=8, depth=1, max_epochs=40)
    runs = []
    for unobserved in (0.0, 5e-3):  # what the fit reported for the slack tendons
        fitted = _fitted(unobserved)
        usable = fitted.usable(3e-3)
        model, record = train_member(
            fitted, settings, usable=usable, robot_config=None, seed=3,
            memory_width=5e-4, bootstrap=True,
        )  # fmt: skip
        runs.append((model.state_dict(), record["history"], fitted, usable))
    (a, history_a, fitted, usable), (b, history_b, _, _) = runs
    assert history_a == history_b
    assert all(torch.equal(a[k], b[k]) for k in a)
    # the network's offset scale is the spread of the taut offsets alone
    rows = np.flatnonzero(usable)
    want = [fitted.offsets[rows][fitted.taut[rows][:, j], j].std() for j in range(4)]
    np.testing.assert_allclose(fitted.taut_offset_scale(rows), want, rtol=1e-3)
    assert np.isfinite(history_a["val"]).all()


def _grouped(shared: np.ndarray, n_groups: int, n_rows: int, missing: float, seed: int):
    """Residuals ``b_g + e_i``: ``b_g ~ N(0, shared)`` per group, ``e_i`` independent
    scatter of a covariance that differs from group to group; entries missing at random."""
    rng = np.random.default_rng(seed)
    t = len(shared)
    groups = np.repeat(np.arange(n_groups), n_rows)
    b = rng.multivariate_normal(np.zeros(t), shared, n_groups)[groups]
    scale = rng.uniform(0.5, 2.0, n_groups)[groups, None]  # the groups' own scatter
    mix = np.array([[1.0, 0.3, 0.0], [0.0, 1.0, -0.4], [0.2, 0.0, 1.0]])[:t, :t]
    e = scale * rng.standard_normal((len(groups), t)) @ mix.T
    observed = rng.random((len(groups), t)) > missing
    return np.where(observed, b + e, np.nan), observed, groups


def test_group_mean_covariance_recovers_the_shared_error() -> None:
    """The method of moments against the covariance the residuals were drawn with: within
    Monte Carlo error (4 standard errors, from repeating the estimate on fresh draws) for
    a full covariance, scatter larger than the shared error, and 25 % of entries missing;
    zero shared error gives (nearly) zero; what the missing entries hold does not matter."""
    shared = np.array([[1.0, 0.5, -0.2], [0.5, 0.8, 0.1], [-0.2, 0.1, 0.5]]) * 0.25
    runs = [group_mean_covariance(*_grouped(shared, 1500, 8, 0.25, seed)) for seed in range(6)]
    estimates = np.array([r[0] for r in runs])
    assert all(r[1] == 1500 and r[2] == [] for r in runs)
    error = estimates.std(axis=0, ddof=1)  # one estimate's standard error
    assert (np.abs(estimates[0] - shared) < 4 * error + 1e-3).all(), (estimates[0], shared)
    assert np.abs(estimates.mean(0) - shared).max() < 0.02
    residuals, observed, groups = _grouped(np.zeros((3, 3)), 1500, 8, 0.25, 7)
    none, _, _ = group_mean_covariance(residuals, observed, groups)
    assert np.abs(none).max() < 0.02 and np.linalg.eigvalsh(none).min() >= -1e-12
    filled = np.where(observed, residuals, 123.0)
    np.testing.assert_array_equal(group_mean_covariance(filled, observed, groups)[0], none)


def test_a_tendon_never_observed_twice_gets_the_largest_variance() -> None:
    """Conservative where the captures say nothing (a tendon slack in nearly every held-out
    capture): the largest variance measured, uncorrelated; none measured is an error."""
    shared = np.diag([1.0, 0.5, 2.0])
    residuals, observed, groups = _grouped(shared, 400, 6, 0.0, 0)
    observed[:, 1] = False
    observed[0, 1] = True  # tendon 1 observed once: its variance cannot be separated
    estimate, _, uninformed = group_mean_covariance(residuals, observed, groups)
    assert uninformed == [1]
    assert estimate[1, 1] == pytest.approx(max(estimate[0, 0], estimate[2, 2]), rel=1e-9)
    assert estimate[1, 1] > 1.0 and estimate[0, 1] == pytest.approx(0.0, abs=1e-12)
    observed[:] = False
    observed[0] = True
    with pytest.raises(ValueError, match=r"no tendon is observed twice in any held-out"):
        group_mean_covariance(residuals, observed, groups)


def test_the_ensemble_records_the_error_of_its_means() -> None:
    """Trained members, then their error on the validation configurations: the model
    error the ensemble carries is the held-out estimate (reported in millimetres)."""
    settings = ActuationTrainSettings(
        n_components=1, width=8, depth=1, max_epochs=30, memory_widths=(5e-4, 1e-3)
    )
    fitted = _fitted(0.0)
    usable = fitted.usable(3e-3)
    ensemble, summary = train_actuation(fitted, settings, usable=usable, robot_config=None)
    val = _validation_mask(fitted.config[usable], settings.val_fraction, settings.val_seed)
    want, n_configs, _ = model_error_covariance(
        ensemble.members, fitted, np.flatnonzero(usable)[val]
    )
    np.testing.assert_allclose(ensemble.model_error, want)
    record = summary["model_error"]
    assert record["configs"] == n_configs == len(np.unique(fitted.config[usable][val]))
    np.testing.assert_allclose(record["sd_mm"], 1e3 * np.sqrt(np.diag(want)))


def test_training_deconvolves_the_fits_error() -> None:
    """Offsets fitted with errors whose covariance differs from capture to capture (each a
    multiple of a mostly common-mode matrix, known up to the factor ``noise_scale``, like
    the fit's): with them deconvolved the learned mixture's covariance is the robot's own
    scatter (the sample covariance of the realised offsets; within 30 % on the diagonal),
    without them that of the fitted ones, about twice as large (within 20 %)."""
    rng = np.random.default_rng(5)
    n_configs, n_trials, t = 150, 8, 3
    config = np.repeat(np.arange(n_configs), n_trials)
    commanded = rng.uniform(-0.01, 0.04, (n_configs, t))[config]
    scatter = np.diag([1.0, 0.6, 0.8]) * 1e-8  # m^2: (0.1 mm)^2 and less
    shape = np.full((t, t), 0.45e-8) + np.diag([0.05e-8] * t)
    estimate = rng.uniform(0.3, 1.7, len(config))[:, None, None] * shape  # what the fit says
    noise = 2.0 * estimate  # what the fit's error is
    realised = rng.multivariate_normal(np.zeros(t), scatter, len(config))
    error = np.einsum(
        "cij,cj->ci", np.linalg.cholesky(noise), rng.standard_normal((len(config), t))
    )
    fitted = FittedCaptures(
        config=config,
        trial=np.tile(np.arange(n_trials), n_configs),
        commanded=commanded,
        effective=commanded + realised + error,
        residual_rms=np.full(len(config), 5e-4),
        converged=np.ones(len(config), dtype=bool),
        taut=np.ones((len(config), t), dtype=bool),
        covariance=estimate,
        noise_scale=2.0,
    )
    np.testing.assert_allclose(fitted.fit_noise, noise)
    learned = {}
    for deconvolve in (True, False):
        settings = ActuationTrainSettings(
            n_components=1, width=8, depth=1, max_epochs=1500, patience=100,
            memory_widths=(5e-4,), deconvolve=deconvolve,
        )  # fmt: skip
        ensemble, summary = train_actuation(fitted, settings, usable=fitted.usable(3e-3),
                                            robot_config=None)  # fmt: skip
        assert summary["deconvolved"] is deconvolve
        _, _, tril, _ = ensemble.members[0].parameters_in_metres(commanded[:50])
        learned[deconvolve] = (tril @ tril.transpose(-1, -2)).double().numpy()[:, 0].mean(0)
    robot, measured = np.diag(np.cov(realised.T)), np.diag(np.cov(fitted.offsets.T))
    np.testing.assert_allclose(np.diag(learned[True]), robot, rtol=0.3)
    assert (np.diag(learned[True]) < 0.7 * measured).all()
    np.testing.assert_allclose(np.diag(learned[False]), measured, rtol=0.2)
