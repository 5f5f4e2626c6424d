"""``tdcr-train``: fit the MDN on ``<paths.data_dir>/<data.name>/``; ``-m`` runs a sweep.

    tdcr-train data=nano                         # one model, K = model.n_components
    tdcr-train -m sweep=n_components             # K = 1..10, one MLflow parent + 10 children
    tdcr-train -m sweep=n_components hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1

Each job is idempotent (``tdcr_mdn.training.sweep``): running the same command again skips
finished jobs and resumes unfinished ones from ``last.ckpt`` in the same MLflow run.
Models go to ``<paths.models_dir>/<sweep_name>/<job>/``; a multirun's summary goes to
``reports/sweep.json``, ``reports/plots/nll_vs_k.csv`` and ``reports/figures/``.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR

log = logging.getLogger(__name__)


def _rank_zero() -> bool:
    """True in the process that owns bookkeeping (DDP ranks > 0 only train).

    Lightning's launcher sets LOCAL_RANK/NODE_RANK for the processes it starts; under SLURM
    with several tasks (submitit + DDP) every task is started by SLURM with SLURM_PROCID.
    """
    for var in ("RANK", "LOCAL_RANK", "NODE_RANK", "GROUP_RANK"):
        if int(os.environ.get(var, 0)) != 0:
            return False
    if int(os.environ.get("SLURM_NTASKS", 1)) > 1 and int(os.environ.get("SLURM_PROCID", 0)):
        return False
    return True


def _read_json(path: Path) -> dict[str, Any] | None:
    import json

    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _data_hashes(dm: Any) -> dict[str, Any]:
    out = {}
    for name, split in (("train", dm.train_data), ("test", dm.test_data)):
        arrays = split.meta.get("arrays", {})
        out[name] = {k: v.get("sha256") for k, v in sorted(arrays.items())}
    return out


def _sha_short(obj: Any) -> str:
    import hashlib
    import json

    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def _callbacks(cfg: DictConfig, job_dir: Path, has_logger: bool) -> list[Any]:
    from hydra.utils import instantiate

    callbacks = []
    for name, cb_cfg in (cfg.get("callbacks") or {}).items():
        if cb_cfg is None:
            continue
        if not has_logger and str(cb_cfg.get("_target_", "")).endswith("LearningRateMonitor"):
            continue  # it needs a logger to write to
        extra = {"dirpath": str(job_dir / "checkpoints")} if name == "model_checkpoint" else {}
        callbacks.append(instantiate(cb_cfg, **extra))
    return callbacks


def _logger(cfg: DictConfig, job_dir: Path, run_id: str | None) -> Any:
    from hydra.utils import instantiate

    if cfg.get("logger") is None or not _rank_zero():
        return False
    target = str(cfg.logger.get("_target_", ""))
    if target.endswith("MLFlowLogger"):
        if run_id is None:
            log.info("tracking.enabled is false: the MLflow logger is off for this run")
            return False
        return instantiate(
            cfg.logger, run_id=run_id, tracking_uri=os.environ["MLFLOW_TRACKING_URI"]
        )
    if target.endswith("CSVLogger"):
        return instantiate(cfg.logger, save_dir=str(job_dir))
    return instantiate(cfg.logger)


def _evaluate(cfg: DictConfig, module: Any, dm: Any) -> dict[str, float]:
    """Validation and test metrics of ``module`` (its current weights), one device."""
    import lightning.pytorch as pl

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


def run(
    cfg: DictConfig, parent: Any | None = None, overrides: Sequence[str] = ()
) -> dict[str, Any]:
    """Train (or skip / resume) one job; return its result record.

    Args:
        cfg: the composed ``train`` config.
        parent: the multirun's ``ParentRun`` (None for a single run).
        overrides: this job's command-line overrides (logged with the run).
    """
    import lightning.pytorch as pl
    import torch
    from hydra.utils import instantiate

    from tdcr_mdn.io import atomic_savefig, atomic_write_bytes, atomic_write_json
    from tdcr_mdn.models.collapse import is_collapsed
    from tdcr_mdn.models.figures import samples_figure
    from tdcr_mdn.training.sweep import (
        TAG_STATUS,
        find_or_create_child,
        flatten,
        job_config,
        job_key,
        job_name,
        log_params_once,
        mlflow_client,
    )

    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    pl.seed_everything(int(cfg.seed), workers=True, verbose=False)

    dm = instantiate(cfg.datamodule)
    dm.setup(None)
    key = job_key(cfg, _data_hashes(dm))
    name = job_name(cfg, parent)
    sweep_dir = Path(cfg.paths.models_dir) / str(cfg.sweep_name)
    job_dir = sweep_dir / name
    parent_key = parent.key if parent is not None else None
    rank_zero = _rank_zero()

    previous = _read_json(job_dir / "result.json")
    state = _read_json(job_dir / "state.json")
    if previous and previous.get("key") == key and not cfg.force:
        log.info("job %s (key %s) already finished: skipping", name, key)
        if parent_key is not None and previous.get("parent_key") != parent_key and rank_zero:
            previous["parent_key"] = parent_key
            atomic_write_json(job_dir / "result.json", previous)
        return {**previous, "skipped": True}
    if rank_zero and job_dir.exists() and (cfg.force or not state or state.get("key") != key):
        log.info("job %s: parameters changed (or force): starting afresh in %s", name, job_dir)
        shutil.rmtree(job_dir)
        state = None
    job_dir.mkdir(parents=True, exist_ok=True)

    run_id = None
    client = None
    if cfg.tracking.enabled and rank_zero:
        client = mlflow_client(cfg)
        run_id, _ = find_or_create_child(
            client, cfg, key=key, name=name, parent=parent, lock_dir=sweep_dir
        )
        resolved = OmegaConf.to_container(cfg, resolve=True)
        assert isinstance(resolved, dict)
        resolved.pop("hydra", None)
        params = flatten(job_config(cfg))
        params["data.sha256"] = _sha_short(_data_hashes(dm))
        log_params_once(client, run_id, params)
        client.set_tag(run_id, "tdcr.overrides", " ".join(overrides)[:5000] or "(none)")
        client.set_tag(run_id, TAG_STATUS, "running")
        client.log_dict(run_id, resolved, "config.yaml")
    resume = job_dir / "checkpoints" / "last.ckpt"
    resumed_from = None
    resumed = resume.is_file()
    if resumed:
        resumed_from = int(torch.load(resume, map_location="cpu", weights_only=True)["epoch"])
    fit_done = bool(state and state.get("key") == key and state.get("fit_done"))
    job_state = {"key": key, "job": name, "run_id": run_id, "parent_key": parent_key}
    if rank_zero:
        atomic_write_json(job_dir / "state.json", {**(state or {}), **job_state})

    module = instantiate(
        cfg.model,
        _convert_="all",
        n_tendons=dm.n_tendons,
        normalisation=dm.normalisation,
        robot_config=dm.robot_config,
        data_format_version=dm.format_version,
    )
    started = time.perf_counter()
    if fit_done:
        epochs = int(state["epochs"])  # type: ignore[index]
    else:
        logger = _logger(cfg, job_dir, run_id)
        callbacks = _callbacks(cfg, job_dir, has_logger=logger is not False)
        trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=logger)
        how = "from scratch" if resumed_from is None else f"resuming after epoch {resumed_from}"
        log.info("job %s: training %s", name, how)
        with warnings.catch_warnings():
            # resuming writes into our own, non-empty checkpoint folder on purpose
            warnings.filterwarnings("ignore", "Checkpoint directory .* exists and is not empty")
            trainer.fit(module, datamodule=dm, ckpt_path=str(resume) if resumed else None)
        if trainer.interrupted:
            raise RuntimeError(f"job {name}: training was interrupted; run again to resume")
        epochs = int(trainer.current_epoch)
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            # DDP is over: evaluation runs on rank 0 alone and must not wait for the others
            torch.distributed.destroy_process_group()
    if not rank_zero:
        return {"job": name, "key": key, "rank": int(os.environ.get("LOCAL_RANK", 0))}
    train_seconds = time.perf_counter() - started
    atomic_write_json(job_dir / "state.json", {**job_state, "fit_done": True, "epochs": epochs})

    best = job_dir / "checkpoints" / "best.ckpt"
    best_epoch = epochs - 1
    if best.is_file():
        payload = torch.load(best, map_location="cpu", weights_only=True)
        module.load_state_dict(payload["state_dict"])
        best_epoch = int(payload["epoch"])
    module.eval()
    metrics = _evaluate(cfg, module, dm)
    module.network.save(job_dir / "mdn.pt")

    n_fig = min(int(cfg.n_figure_configs), dm.test_configs.size)
    figure = None
    if n_fig > 0:
        picks = dm.test_configs[:: max(1, dm.test_configs.size // n_fig)][:n_fig]
        fig = samples_figure(module.network, dm.test_data, picks.tolist(), seed=int(cfg.seed))
        figure = Path(cfg.outputs.figures_dir) / f"{cfg.sweep_name}_{name}_samples.png"
        atomic_savefig(fig, job_dir / "samples.png", dpi=110)
        atomic_write_bytes(figure, (job_dir / "samples.png").read_bytes())

    result = {
        "job": name,
        "key": key,
        "parent_key": parent_key,
        "run_id": run_id,
        "n_components": int(cfg.model.n_components),
        "n_tendons": dm.n_tendons,
        "metrics": metrics,
        "collapsed": is_collapsed(metrics, prefix="best/val/mode/"),
        "epochs": epochs,
        "best_epoch": best_epoch,
        "resumed_from_epoch": resumed_from,
        "train_seconds": train_seconds,
        "model_dir": str(job_dir),
        "units": "nll: mean negative log-likelihood per point, nats, coordinates in metres",
    }
    atomic_write_json(job_dir / "result.json", result)
    if client is not None and run_id is not None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        client.log_batch(
            run_id,
            metrics=[Metric(k, v, now, epochs) for k, v in metrics.items()]
            + [Metric("best/epoch", float(best_epoch), now, epochs)],
        )
        for file, folder in (
            ("checkpoints/best.ckpt", "checkpoints"),
            ("checkpoints/last.ckpt", "checkpoints"),
            ("mdn.pt", "checkpoints"),
            ("result.json", None),
            ("samples.png", "figures"),
        ):
            if (job_dir / file).is_file():
                client.log_artifact(run_id, str(job_dir / file), folder)
        client.set_tag(run_id, TAG_STATUS, "done")
        client.set_terminated(run_id, "FINISHED")
    log.info(
        "job %s: val NLL %.4f, test NLL %.4f nats/point (m), %d epochs, %.1f s",
        name,
        metrics["best/val/nll"],
        metrics["test/nll"],
        epochs,
        train_seconds,
    )
    return {**result, "skipped": False, "figure": str(figure) if figure else None}


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from tdcr_mdn.training.sweep import PARENT_ENV, ParentRun

    hc = HydraConfig.get()
    parent = None
    if hc.mode == RunMode.MULTIRUN and os.environ.get(PARENT_ENV):
        parent = ParentRun.from_json(os.environ[PARENT_ENV])
    run(cfg, parent=parent, overrides=list(hc.overrides.task))


if __name__ == "__main__":
    main()
