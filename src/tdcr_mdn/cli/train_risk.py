"""``tdcr-train-risk``: the whole-shape risk model from a training split (``conf/train_risk.yaml``).

Writes ``outputs.model`` (what ``RiskModel.load()`` reads), the fitted captures, the
summary (DVC metrics) and a figure, and one MLflow run (``tdcr.stage=train-risk``: fit
statistics, each ensemble member's NLL curves ``risk/member<i>/train_nll`` and
``risk/member<i>/val_nll``, ``risk/best_val_nll``, ``risk/model_error/*``, the model).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR, one_run_at_a_time, register_configs
from tdcr_mdn.config import build, to_plain
from tdcr_mdn.data import load_split
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.data.split import dataset_sha256
from tdcr_mdn.models.network import canonical_json, physical_robot
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.registry import log_actuation
from tdcr_mdn.tracking.runs import Tracker, metrics_of, params_of
from tdcr_mdn.training.risk import (
    ActuationFitSettings,
    ActuationTrainSettings,
    summary_record,
    train_risk_model,
    write_outputs,
    write_summary,
)

register_configs(
    {"fit": ActuationFitSettings, "actuation": ActuationTrainSettings},
    robot=RobotSpec,
    data=DataPreset,
)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Fit the captures, train the offset network, write and log everything; the summary."""
    with compute_threads(cfg.threads), one_run_at_a_time(cfg.outputs.model, "tdcr-train-risk"):
        tracker = Tracker.from_config(cfg.tracking)  # its run starts with the stage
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
    write_outputs(
        model,
        fitted,
        record,
        model_file=cfg.outputs.model,
        fits_file=cfg.outputs.fits,
        figure_file=cfg.outputs.figure,
        max_residual=float(cfg.fit.max_residual),
        seed=int(cfg.seed),
    )
    data = {"split": str(split_dir), "sha256": dataset_sha256(split)}
    summary = {**summary_record(record), "data": data}
    write_summary(cfg.outputs.summary, summary)
    histories = [m["history"] for m in record["training"]["members"]]
    if tracker is not None:
        _log(tracker, cfg, model, summary, histories)
    return summary


def _log(tracker: Tracker, cfg: DictConfig, model: Any, summary: dict, histories: list) -> None:
    """One ``train-risk`` run: params, fit statistics, curves, files, the registered model."""
    data = summary["data"]
    tags = {T.STAGE: "train-risk", T.DATA: data["split"], T.DATA_SHA: data["sha256"]}
    run_id = tracker.create_run("train-risk", tags, start_time=tracker.opened_ms)
    with tracker.finishing(run_id):
        blocks = {k: to_plain(cfg[k]) for k in ("fit", "actuation", "robot")}
        tracker.log_params(run_id, params_of({**blocks, "seed": cfg.seed}))
        tracker.log_metrics(run_id, metrics_of(summary["fit"], "risk/fit"))
        tracker.log_metrics(run_id, metrics_of(summary["training"], "risk"))  # NLL, model error
        for i, history in enumerate(histories):
            tracker.log_curve(run_id, f"risk/member{i}/train_nll", history["train"])
            tracker.log_curve(run_id, f"risk/member{i}/val_nll", history["val"])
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
        f"usable), val NLL {training['best_val_nll']:.3f} nats, mean offsets' error "
        f"{training['model_error']['sd_mm_max']:.3f} mm (held out); {cfg.outputs.model}"
    )


if __name__ == "__main__":
    main()
