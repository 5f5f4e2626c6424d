"""Training the offset network: a slack tendon's offset is not observed, so what the fit
wrote there must not change the model."""

from __future__ import annotations

import numpy as np
import torch

from tdcr_mdn.training.risk import ActuationTrainSettings, FittedCaptures, train_member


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
