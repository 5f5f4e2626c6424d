"""Fit one job's MDN with Lightning, evaluate its best epoch, write its files.

``fit`` builds the callbacks, logger and trainer of the ``callbacks``, ``logger`` and
``trainer`` groups and trains (resuming from ``last.ckpt`` when there is one);
``restore_best`` and ``evaluate`` measure the best epoch on one device, and
``samples_figures`` draws its predictions beside the captured clouds.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from tdcr_mdn.io import atomic_savefig, atomic_write_bytes
from tdcr_mdn.models.figures import samples_figure
from tdcr_mdn.models.module import MDNModule
from tdcr_mdn.training.job import Job

log = logging.getLogger(__name__)


def build_module(cfg: DictConfig, dm: Any) -> MDNModule:
    """The ``model`` group's module for the datamodule's tendons, normalisation and robot."""
    return instantiate(
        cfg.model,
        _convert_="all",
        n_tendons=dm.n_tendons,
        normalisation=dm.normalisation,
        robot_config=dm.robot_config,
        data_format_version=dm.format_version,
    )


def callbacks(cfg: DictConfig, folder: Path, *, has_logger: bool) -> list[pl.Callback]:
    """The ``callbacks`` group; checkpoints go to ``<folder>/checkpoints``."""
    out = []
    for name, cb_cfg in (cfg.get("callbacks") or {}).items():
        if cb_cfg is None:
            continue
        if not has_logger and str(cb_cfg.get("_target_", "")).endswith("LearningRateMonitor"):
            continue  # it needs a logger to write to
        extra = {"dirpath": str(folder / "checkpoints")} if name == "model_checkpoint" else {}
        out.append(instantiate(cb_cfg, **extra))
    return out


def logger(cfg: DictConfig, folder: Path, *, run_id: str | None, tracking_uri: str | None) -> Any:
    """The ``logger`` group's logger (False for none): MLflow writes into the job's run."""
    if cfg.get("logger") is None:
        return False
    target = str(cfg.logger.get("_target_", ""))
    if target.endswith("MLFlowLogger"):
        if run_id is None:
            log.info("tracking is off: the MLflow logger is off for this run")
            return False
        return instantiate(cfg.logger, run_id=run_id, tracking_uri=tracking_uri)
    if target.endswith("CSVLogger"):
        return instantiate(cfg.logger, save_dir=str(folder))
    return instantiate(cfg.logger)


def resumed_epoch(job: Job) -> int | None:
    """The epoch stored in the job's ``last.ckpt`` (None when there is none)."""
    if not job.last_checkpoint.is_file():
        return None
    payload = torch.load(job.last_checkpoint, map_location="cpu", weights_only=True)
    return int(payload["epoch"])


def fit(cfg: DictConfig, module: MDNModule, dm: Any, job: Job, *, train_logger: Any) -> int:
    """Train (or resume) ``module``; return the number of epochs trained."""
    trainer = instantiate(
        cfg.trainer,
        callbacks=callbacks(cfg, job.folder, has_logger=train_logger is not False),
        logger=train_logger,
    )
    resume = job.last_checkpoint if job.last_checkpoint.is_file() else None
    with warnings.catch_warnings():
        # resuming writes into our own, non-empty checkpoint folder on purpose
        warnings.filterwarnings("ignore", "Checkpoint directory .* exists and is not empty")
        trainer.fit(module, datamodule=dm, ckpt_path=str(resume) if resume else None)
    if trainer.interrupted:
        raise RuntimeError(f"job {job.name}: training was interrupted; run again to resume")
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        # DDP is over: evaluation runs on rank 0 alone and must not wait for the others
        torch.distributed.destroy_process_group()
    return int(trainer.current_epoch)


def evaluate(module: MDNModule, dm: Any) -> dict[str, float]:
    """Validation (``best/val/...``) and test (``test/...``) metrics of ``module``, one CPU."""
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    metrics: dict[str, float] = {}
    for result in trainer.validate(module, datamodule=dm, verbose=False):
        metrics.update({f"best/{k}": float(v) for k, v in result.items()})
    for result in trainer.test(module, datamodule=dm, verbose=False):
        metrics.update({k: float(v) for k, v in result.items()})
    return metrics


def samples_figures(
    module: MDNModule, dm: Any, job: Job, *, n_configs: int, seed: int, copy_to: Path
) -> Path | None:
    """The samples-vs-captured figure of ``n_configs`` test configurations, in the job
    folder and copied to ``copy_to`` (None when ``n_configs`` is 0)."""
    n_fig = min(int(n_configs), dm.test_configs.size)
    if n_fig <= 0:
        return None
    picks = dm.test_configs[:: max(1, dm.test_configs.size // n_fig)][:n_fig]
    fig = samples_figure(module.network, dm.test_data, picks.tolist(), seed=seed)
    atomic_savefig(fig, job.folder / "samples.png", dpi=110)
    atomic_write_bytes(copy_to, (job.folder / "samples.png").read_bytes())
    return copy_to


def restore_best(module: MDNModule, job: Job, epochs: int) -> int:
    """Load ``best.ckpt`` into ``module`` (eval mode); return its epoch (the last epoch,
    ``epochs - 1``, when the job has no best checkpoint)."""
    best_epoch = epochs - 1
    if job.best_checkpoint.is_file():
        payload = torch.load(job.best_checkpoint, map_location="cpu", weights_only=True)
        module.load_state_dict(payload["state_dict"])
        best_epoch = int(payload["epoch"])
    module.eval()
    return best_epoch
