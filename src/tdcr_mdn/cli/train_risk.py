"""``tdcr-train-risk``: the whole-shape risk model from a training split (``conf/train_risk.yaml``).

Writes ``outputs.model`` (what ``RiskModel.load()`` reads), the fitted captures, the
summary (DVC metrics) and a figure, and one MLflow run (``tdcr.stage=train-risk``: fit
statistics, the NLL curves ``risk/train_nll`` and ``risk/val_nll``, the registered model).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR, register_configs
from tdcr_mdn.config import build, to_plain
from tdcr_mdn.data import load_split
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.data.split import dataset_sha256
from tdcr_mdn.io import atomic_open, atomic_savefig, atomic_write_json
from tdcr_mdn.models.figures import offsets_figure
from tdcr_mdn.models.network import canonical_json, physical_robot
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.registry import log_actuation
from tdcr_mdn.tracking.runs import Tracker, metrics_of, params_of
from tdcr_mdn.training.risk import ActuationFitSettings, ActuationTrainSettings, train_risk_model

register_configs(
    {"fit": ActuationFitSettings, "actuation": ActuationTrainSettings},
    robot=RobotSpec,
    data=DataPreset,
)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Fit the captures, train the offset network, write and log everything; the summary."""
    with compute_threads(cfg.threads):
        split_dir = cfg.split_path or Path(cfg.paths.data_dir) / str(cfg.data.name) / "train"
        split, robot_config = load_split(split_dir), to_plain(cfg.robot)
        recorded = split.meta.get("robot")
        if recorded is not None and canonical_json(physical_robot(recorded)) != canonical_json(
            physical_robot(robot_config)
        ):
            raise ValueError(f"robot={robot_config.get('name')!r} is not the robot of {split_dir}")
        model, fitted, record = train_risk_model(
            TendonRobot.from_config(robot_config),
            split,
            build(ActuationFitSettings, cfg.fit, field="fit"),
            build(ActuationTrainSettings, cfg.actuation, field="actuation"),
            robot_config=robot_config,
            seed=int(cfg.seed),
        )
        rng = np.random.default_rng(int(cfg.seed))
        n, t = len(fitted.commanded), model.n_tendons
        sampled = model.sample_each(fitted.commanded, rng.random(n), rng.standard_normal((n, t)))
    model.save(cfg.outputs.model)
    with atomic_open(cfg.outputs.fits, "wb") as f:
        np.savez(f, allow_pickle=False, **fitted.arrays())
    usable = fitted.usable(float(cfg.fit.max_residual))
    fig = offsets_figure(fitted.offsets[usable], sampled[usable], record["training"]["history"])
    atomic_savefig(fig, cfg.outputs.figure, dpi=110)
    summary = {**record, "data": {"split": str(split_dir), "sha256": dataset_sha256(split)}}
    summary["training"] = {k: v for k, v in record["training"].items() if k != "history"}
    atomic_write_json(cfg.outputs.summary, summary)
    tracker = Tracker.from_config(cfg.tracking)
    if tracker is not None:
        _log(tracker, cfg, model, summary, record["training"]["history"])
    return summary


def _log(tracker: Tracker, cfg: DictConfig, model: Any, summary: dict, history: dict) -> None:
    """One ``train-risk`` run: params, fit statistics, curves, files, the registered model."""
    tags = {
        T.STAGE: "train-risk",
        T.DATA: summary["data"]["split"],
        T.DATA_SHA: summary["data"]["sha256"],
    }
    with tracker.finishing(tracker.create_run("train-risk", tags)) as run_id:
        blocks = {k: to_plain(cfg[k]) for k in ("fit", "actuation", "robot")}
        tracker.log_params(run_id, params_of({**blocks, "seed": cfg.seed}))
        tracker.log_metrics(run_id, metrics_of(summary["fit"], "risk/fit"))
        tracker.log_metrics(run_id, metrics_of(summary["training"], "risk/training"))
        tracker.log_curve(run_id, "risk/train_nll", history["train"])
        tracker.log_curve(run_id, "risk/val_nll", history["val"])
        files = [
            (cfg.outputs.summary, None),
            (cfg.outputs.figure, "figures"),
            (cfg.outputs.model, "model_file"),
        ]
        tracker.log_artifacts(run_id, files)
        name = cfg.registry.name if cfg.registry.enabled else None
        log_actuation(model, run_id=run_id, registered_model_name=name)


@hydra.main(config_path=str(CONF_DIR), config_name="train_risk", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Console script ``tdcr-train-risk``."""
    summary = run(cfg)
    fit, training = summary["fit"], summary["training"]
    print(
        f"tdcr-train-risk: {fit['captures']} captures ({100 * fit['usable_fraction']:.0f} % "
        f"usable), val NLL {training['best_val_nll']:.3f} nats; {cfg.outputs.model}"
    )


if __name__ == "__main__":
    main()
