"""``tdcr-risk``: is ``P_robot`` calibrated against the simulated robot? (``conf/risk.yaml``).

Writes ``outputs.metrics`` (DVC metrics: per environment and pooled, the calibration of the
risk model and of the two baselines, and the path-resolution check), the per-motion table
and figures under ``outputs.dir``, and one MLflow run (``tdcr.stage=risk``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR, one_run_at_a_time, register_configs
from tdcr_mdn.config import build, to_plain
from tdcr_mdn.headline import write_record
from tdcr_mdn.planning import risk_validation as V
from tdcr_mdn.planning.pipeline import predictor
from tdcr_mdn.planning.risk import RiskModel
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.artifacts import load_model, resolve_model
from tdcr_mdn.tracking.lineage import link_model
from tdcr_mdn.tracking.runs import Tracker, metrics_of, params_of

register_configs({"motions": V.PathSetSettings}, robot=RobotSpec, uncertainty=HysteresisConfig)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Validate in every environment of ``cfg.environments``; write, log, return the summary."""
    with compute_threads(cfg.threads), one_run_at_a_time(cfg.outputs.dir, "tdcr-risk"):
        robot = TendonRobot.from_config(cfg.robot)
        tracker = Tracker.from_config(cfg.tracking)
        client = tracker.client if tracker is not None else None
        ref = resolve_model(cfg.checkpoint, cfg.paths.sweeps_dir, client=client)
        settings = V.ValidationRun(
            risk=RiskModel.load(cfg.risk_model, robot=robot, tracking_uri=cfg.tracking.uri),
            predict_mixture=predictor(load_model(ref.uri, tracking_uri=cfg.tracking.uri)),
            hysteresis=build(HysteresisConfig, cfg.uncertainty, field="uncertainty"),
            motions=build(V.PathSetSettings, cfg.motions, field="motions"),
            **{k: cfg[k] for k in ("n_rollouts", "n_samples", "clearance", "margin", "seed")},
            max_body_step=float(cfg.max_body_step),
            resolution_paths=int(cfg.resolution_paths),
        )
        results = {
            name: V.validate_environment(
                robot, instantiate(cfg.envs[name], _convert_="all"), settings
            )
            for name in cfg.environments
        }
    summary = V.summarize(results, model_uri=ref.uri, risk_model=str(cfg.risk_model))
    files = V.write_results(results, summary, Path(cfg.outputs.dir))
    write_record(cfg.outputs.metrics, summary, V.RISK_HEADLINE)
    if tracker is not None:
        tags = {T.STAGE: "risk", T.MODEL_URI: ref.uri}
        run_id = tracker.create_run("risk", tags, start_time=tracker.opened_ms)
        link_model(tracker, run_id, ref)  # the MDN's version, sweep and data
        with tracker.finishing(run_id):
            blocks = ("motions", "uncertainty", "environments", "checkpoint")
            plain = {k: to_plain(cfg[k]) for k in blocks}
            plain.update({k: cfg[k] for k in ("n_rollouts", "n_samples", "clearance", "margin")})
            tracker.log_params(run_id, params_of({**plain, "risk_model": str(cfg.risk_model)}))
            tracker.log_metrics(run_id, metrics_of(_numbers(summary), "risk"))
            tracker.log_artifacts(
                run_id, [(cfg.outputs.metrics, None)] + [(f, "figures") for f in files]
            )
    return summary


def _numbers(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without its per-bin lists (metrics are the scalars)."""
    return {k: _numbers(v) if isinstance(v, dict) else v for k, v in summary.items() if k != "bins"}


@hydra.main(config_path=str(CONF_DIR), config_name="risk", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Console script ``tdcr-risk``."""
    pooled = run(cfg)["pooled"]["robot_risk"]
    print(
        f"tdcr-risk: P_robot over {pooled['n']} motions: ECE {pooled['ece']:.3f}, Brier "
        f"{pooled['brier']:.3f}, Spearman {pooled['spearman']:.2f}; {cfg.outputs.metrics}"
    )


if __name__ == "__main__":
    main()
