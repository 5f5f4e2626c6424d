"""MDNModule: overfitting one batch, fast_dev_run at K = 1 and 10, collapse metrics."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from tdcr_mdn.data.datamodule import CloudDataModule
from tdcr_mdn.models.collapse import collapse_metrics, is_collapsed
from tdcr_mdn.models.module import MDNModule


def _module(dm: CloudDataModule, k: int, lr: float = 3e-3) -> MDNModule:
    return MDNModule(
        n_components=k,
        width=64,
        depth=2,
        optimizer=functools.partial(torch.optim.Adam, lr=lr),
        n_tendons=dm.n_tendons,
        normalisation=dm.normalisation,
        robot_config=dm.robot_config,
    )


def _trainer(**kwargs) -> pl.Trainer:
    return pl.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        **kwargs,
    )


def test_overfitting_one_batch_drives_nll_down(toy_data: Path) -> None:
    torch.manual_seed(0)
    dm = CloudDataModule(
        toy_data, batch_size=8, points_per_config=128, eval_points_per_config=128, overfit_batches=1
    )
    dm.setup("fit")
    module = _module(dm, k=3, lr=5e-3)
    before = _trainer().validate(module, datamodule=dm, verbose=False)[0]["val/nll"]
    _trainer(max_epochs=60, check_val_every_n_epoch=60).fit(module, datamodule=dm)
    after = _trainer().validate(module, datamodule=dm, verbose=False)[0]["val/nll"]
    # nats per point (metres): from an untrained spread over the whole cloud down to
    # millimetre-scale components along the body
    assert before - after > 3.0, (before, after)


@pytest.mark.parametrize("k", [1, 10])
def test_fast_dev_run(toy_data: Path, k: int) -> None:
    dm = CloudDataModule(toy_data, batch_size=4, points_per_config=32, eval_points_per_config=32)
    dm.setup("fit")
    module = _module(dm, k=k)
    trainer = _trainer(fast_dev_run=True)
    trainer.fit(module, datamodule=dm)
    metrics = trainer.callback_metrics
    for key in (
        "train/nll",
        "val/nll",
        "val/mode/min_weight",
        "val/mode/effective_k",
        "val/mode/dead_fraction",
        f"val/mode/weight_k{k:02d}",
    ):
        assert key in metrics and math.isfinite(float(metrics[key])), key
    assert 1.0 - 1e-5 <= float(metrics["val/mode/effective_k"]) <= k + 1e-5
    result = trainer.test(module, datamodule=dm, verbose=False)[0]
    assert math.isfinite(result["test/nll"])
    assert abs(sum(result[f"test/mode/weight_k{i + 1:02d}"] for i in range(k)) - 1) < 1e-4


def test_collapse_metrics_values() -> None:
    m = collapse_metrics(torch.tensor([0.5, 0.5, 0.0, 0.0]), dead_weight=0.01)
    assert m["min_weight"] == 0.0
    assert m["effective_k"] == pytest.approx(2.0)
    assert m["dead_fraction"] == 0.5
    assert m["weight_k01"] == 0.5 and m["weight_k04"] == 0.0
    uniform = collapse_metrics(torch.full((5,), 0.2), dead_weight=0.01)
    assert uniform["effective_k"] == pytest.approx(5.0) and uniform["dead_fraction"] == 0.0
    assert is_collapsed({"val/mode/dead_fraction": 0.5})
    assert not is_collapsed({"val/mode/dead_fraction": 0.0})
    with pytest.raises(ValueError, match="mean_weights"):
        collapse_metrics(torch.tensor([0.5, -0.1]), dead_weight=0.01)


def test_module_rejects_bad_arguments() -> None:
    opt = functools.partial(torch.optim.Adam, lr=1e-3)
    with pytest.raises(ValueError, match=r"dead_weight=1\.5"):
        MDNModule(n_components=2, optimizer=opt, dead_weight=1.5)
    with pytest.raises(ValueError, match="normalisation keys"):
        MDNModule(n_components=2, optimizer=opt, normalisation={"mean": [0.0]})
