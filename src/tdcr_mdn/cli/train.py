"""``tdcr-train``: fit the MDN on ``<paths.data_dir>/<data.name>/``; ``-m`` runs a sweep.

    tdcr-train data=nano                         # one model, K = model.n_components
    tdcr-train -m sweep=n_components             # K = 1..10, one MLflow parent + 10 children
    tdcr-train -m sweep=n_components hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
    tdcr-train -m hparams_search=mdn_optuna      # Optuna search at a fixed K (optuna.db)

Each job is idempotent (``tdcr_mdn.training.job``): running the same command again skips
finished jobs and resumes unfinished ones from ``last.ckpt`` in the same MLflow run.
Models go to ``<paths.models_dir>/<sweep_name>/<job>/``; a multirun's summary goes to
``reports/sweeps/<sweep_name>.json``, ``reports/plots/nll_vs_k/<sweep_name>.csv`` and
``reports/figures/train/<sweep_name>/`` (``tdcr_mdn.training.sweep.sweep_name_of``: an unnamed
multirun is ``adhoc-<hash of its overrides>``). ``main`` returns the job's
``optimized_metric`` (the validation NLL unless set), the value a sweeper such as Optuna's
minimises.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import hydra
import lightning.pytorch as pl
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR, register_configs
from tdcr_mdn.cli.callbacks import parent_of_job
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking.runs import Tracker
from tdcr_mdn.training.sweep import ParentRun
from tdcr_mdn.training.train import train_job

# the schemas of the config groups this app composes
register_configs(data=DataPreset)
# what main returns to the sweeper without an ``optimized_metric`` in the config
DEFAULT_METRIC = "best/val/nll"


def is_rank_zero() -> bool:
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


def run(
    cfg: DictConfig, parent: ParentRun | None = None, overrides: Sequence[str] = ()
) -> dict[str, Any]:
    """Train (or skip / resume) one job; return its result record.

    Args:
        cfg: the composed ``train`` config.
        parent: the multirun's ``ParentRun`` (None for a single run).
        overrides: this job's command-line overrides (logged with the run).
    """
    owner = is_rank_zero()
    with compute_threads(cfg.get("threads")):
        pl.seed_everything(int(cfg.seed), workers=True, verbose=False)
        tracker = Tracker.from_config(cfg.tracking) if owner else None
        return train_job(cfg, parent=parent, overrides=overrides, tracker=tracker, owner=owner)


def objective(result: Mapping[str, Any], metric: str) -> float | None:
    """``metric`` of a job's result record, as a float (None in a DDP rank that only trains)."""
    if result.get("rank_zero") is False:
        return None
    metrics = result["metrics"]
    if metric not in metrics:
        raise ValueError(
            f"optimized_metric={metric!r}: not a metric of the job; allowed: {sorted(metrics)}"
        )
    return float(metrics[metric])


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    """Console script ``tdcr-train``; returns the job's ``optimized_metric`` for a sweeper."""
    hc = HydraConfig.get()
    parent = parent_of_job(hc.sweep.dir) if hc.mode == RunMode.MULTIRUN else None
    result = run(cfg, parent=parent, overrides=list(hc.overrides.task))
    return objective(result, str(cfg.get("optimized_metric") or DEFAULT_METRIC))


if __name__ == "__main__":
    main()
