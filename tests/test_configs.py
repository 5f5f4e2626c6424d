"""Every option of every group of conf/train.yaml composes and instantiates."""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.data.datamodule import CloudDataModule
from tdcr_mdn.models.module import MDNModule
from tests.helpers.paths import CONF_DIR as CONF

NORM = {
    "input_mean": [0.0] * 4,
    "input_scale": [1.0] * 4,
    "output_mean": [0.0] * 3,
    "output_scale": [1.0] * 3,
}


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def train_cfg(tmp_path: Path, *overrides: str) -> DictConfig:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("train", overrides=[f"paths.root_dir={tmp_path}", *overrides])


def test_every_group_has_its_options() -> None:
    assert {"cpu", "gpu", "ddp"} <= set(options("trainer"))
    assert {"mlflow", "csv"} <= set(options("logger"))
    assert "n_components" in options("sweep")
    assert "overfit_batch" in options("experiment")
    assert {"nano", "default", "paper"} <= set(options("data"))


def test_default_config_instantiates(tmp_path: Path, mlflow_uri: str) -> None:
    cfg = train_cfg(tmp_path, f"tracking.uri={mlflow_uri}")
    OmegaConf.resolve(cfg)
    assert cfg.datamodule.data_dir == f"{tmp_path}/data/default"
    assert isinstance(instantiate(cfg.datamodule), CloudDataModule)
    module = instantiate(cfg.model, n_tendons=4, normalisation=NORM)
    assert isinstance(module, MDNModule)
    assert isinstance(module.configure_optimizers()["optimizer"], torch.optim.Optimizer)
    callbacks = [instantiate(c) for c in cfg.callbacks.values() if c is not None]
    assert isinstance(instantiate(cfg.trainer, callbacks=callbacks), pl.Trainer)
    assert instantiate(cfg.logger) is not None


@pytest.mark.parametrize("name", options("model"))
def test_model_options(tmp_path: Path, name: str) -> None:
    cfg = train_cfg(tmp_path, f"model={name}")
    module = instantiate(cfg.model, n_tendons=4, normalisation=NORM)
    assert module.network.n_components == cfg.model.n_components
    module.configure_optimizers()


@pytest.mark.parametrize("name", options("datamodule"))
def test_datamodule_options(tmp_path: Path, name: str) -> None:
    cfg = train_cfg(tmp_path, f"datamodule={name}")
    assert isinstance(instantiate(cfg.datamodule), CloudDataModule)


@pytest.mark.parametrize("name", options("data"))
def test_data_presets_point_the_datamodule_at_their_folder(tmp_path: Path, name: str) -> None:
    cfg = train_cfg(tmp_path, f"data={name}")
    assert cfg.data.name == name
    assert Path(instantiate(cfg.datamodule).data_dir) == tmp_path / "data" / name


@pytest.mark.parametrize("name", options("trainer"))
def test_trainer_options(tmp_path: Path, name: str) -> None:
    cfg = train_cfg(tmp_path, f"trainer={name}")
    extra = {}
    if cfg.trainer.accelerator in ("gpu", "auto") and not torch.cuda.is_available():
        extra["accelerator"] = "cpu"  # instantiate the rest of the option on this machine
    trainer = instantiate(cfg.trainer, **extra)
    assert isinstance(trainer, pl.Trainer)
    if name == "ddp":
        assert type(trainer.strategy).__name__ == "DDPStrategy"
        assert trainer.num_devices == 2


@pytest.mark.parametrize("name", options("logger"))
def test_logger_options(tmp_path: Path, mlflow_uri: str, name: str) -> None:
    cfg = train_cfg(tmp_path, f"logger={name}", f"tracking.uri={mlflow_uri}")
    logger = instantiate(cfg.logger)
    assert type(logger).__name__ == {"mlflow": "MLFlowLogger", "csv": "CSVLogger"}[name]


@pytest.mark.parametrize("name", options("callbacks"))
def test_callbacks_options(tmp_path: Path, name: str) -> None:
    cfg = train_cfg(tmp_path, f"callbacks={name}")
    callbacks = [instantiate(c) for c in cfg.callbacks.values() if c is not None]
    assert callbacks and all(isinstance(c, pl.Callback) for c in callbacks)


@pytest.mark.parametrize("name", options("sweep"))
def test_sweep_options(tmp_path: Path, name: str) -> None:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[f"paths.root_dir={tmp_path}", f"sweep={name}"],
            return_hydra_config=True,
        )
    assert cfg.sweep_name == name
    params = cfg.hydra.sweeper.params
    assert params, "a sweep sets hydra.sweeper.params"
    if name == "n_components":
        assert params["model.n_components"] == "range(1,11)"
    instantiate(cfg.hydra.callbacks.sweep)


@pytest.mark.parametrize("name", options("experiment"))
def test_experiment_options(tmp_path: Path, name: str) -> None:
    cfg = train_cfg(tmp_path, f"experiment={name}")
    assert isinstance(instantiate(cfg.datamodule), CloudDataModule)
    module = instantiate(cfg.model, n_tendons=4, normalisation=NORM)
    module.configure_optimizers()
    callbacks = [instantiate(c) for c in cfg.callbacks.values() if c is not None]
    assert isinstance(instantiate(cfg.trainer, callbacks=callbacks), pl.Trainer)
    if name == "overfit_batch":
        assert cfg.datamodule.overfit_batches == 1 and cfg.callbacks.early_stopping is None
