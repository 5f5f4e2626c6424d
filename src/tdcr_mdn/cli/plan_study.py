"""``tdcr-plan-study``: pool the planning study's environments (``conf/plan_study.yaml``).

Reads the finished task records of ``make plan-study`` and writes ``outputs.metrics`` (per
environment and pooled: solved / solvable, initial -> optimised point bound, ``P_robot``
and simulated rate, BO against the baselines with paired Wilcoxon tests), the figure, and
one MLflow run (``tdcr.stage=plan-study``).
"""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.io import atomic_write_json
from tdcr_mdn.planning.study import study_records, study_summary, write_study_figure
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import Tracker, metrics_of, params_of


def run(cfg: DictConfig) -> dict[str, Any]:
    """Pool the study; write the report and figure, log them; return the report."""
    envs = [str(e) for e in cfg.envs]
    by_env = study_records(cfg.study_dir, cfg.objective, envs)
    summary = study_summary(by_env, cfg.objective)
    atomic_write_json(cfg.outputs.metrics, summary)
    figure = write_study_figure(summary, cfg.outputs.figure)
    tracker = Tracker.from_config(cfg.tracking)
    if tracker is not None:  # one run per reading: a study read while it runs differs later
        run_name = f"plan-study-{cfg.objective}"
        run_id = tracker.create_run(run_name, {T.STAGE: "plan-study"}, start_time=tracker.opened_ms)
        with tracker.finishing(run_id):
            tracker.log_params(run_id, params_of({"objective": cfg.objective, "envs": envs}))
            tracker.log_metrics(run_id, metrics_of(summary, "study"))
            tracker.log_dict(run_id, summary, "plan_study.json")
            if figure is not None:
                tracker.log_artifacts(run_id, [(figure, "figures")])
    return summary


@hydra.main(config_path=str(CONF_DIR), config_name="plan_study", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Console script ``tdcr-plan-study``."""
    summary = run(cfg)
    for env, s in summary["environments"].items():
        print(
            f"tdcr-plan-study {env}: {s['tasks_finished']} of {s['tasks_planned']} tasks "
            f"finished, {s.get('tasks_solved')} solved of {s.get('tasks_solvable')} solvable"
        )
    print(f"tdcr-plan-study: {cfg.outputs.metrics}")


if __name__ == "__main__":
    main()
