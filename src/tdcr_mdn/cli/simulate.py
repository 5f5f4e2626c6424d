"""``tdcr-simulate``: the simulated lab writes ``<paths.data_dir>/<data.name>/{train,test}``.

One MLflow run per call (the configs as params; counts, dropped configurations and timings
as ``simulate/...`` metrics; the Fig. 3-style figure and the summary as artifacts; tagged
with the data set's sha256). Work already done is skipped: finished shards come from the
cache, finished splits generated with the same configuration are kept as they are, so a
run stopped by a full disk resumes when run again. Two runs of the same data set never
write it together: the second waits for the first, then reuses its data set.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR, register_configs
from tdcr_mdn.config import build
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.headline import write_record
from tdcr_mdn.io import DiskFullError, atomic_savefig
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.sim.figures import capture_figure
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.sim.protocol import SIMULATE_HEADLINE, generate_dataset, generation_summary
from tdcr_mdn.sim.sensor import SensorConfig
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import Tracker, metrics_of, params_of

# the schemas of the config groups this app composes
register_configs(
    robot=RobotSpec, uncertainty=HysteresisConfig, sensor=SensorConfig, data=DataPreset
)

GROUPS = ("robot", "uncertainty", "sensor", "data")  # define a data set (in its meta.json)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Generate (or reuse) the data set of ``cfg.data``; write the figure and summary.

    A full disk raises :class:`DiskFullError` naming the file and saying that a rerun
    resumes (finished shards and splits are kept).
    """
    try:
        return _simulate(cfg)
    except DiskFullError as err:
        cache = Path(cfg.paths.cache_dir) / "simulate"
        resume = f"a rerun resumes: tdcr-simulate keeps the finished shards (in {cache}) and splits"
        raise DiskFullError(err.path, err.cause, hint=resume) from err


def _simulate(cfg: DictConfig) -> dict[str, Any]:
    tracker = Tracker.from_config(cfg.tracking)  # its run starts with the stage
    plain = {group: OmegaConf.to_container(cfg[group], resolve=True) for group in GROUPS}
    protocol = build(DataPreset, plain["data"], field="data")
    with compute_threads(cfg.threads):
        robot = TendonRobot.from_config(plain["robot"])
        t0 = time.perf_counter()
        result = generate_dataset(
            robot,
            hysteresis=build(HysteresisConfig, plain["uncertainty"], field="uncertainty"),
            sensor=build(SensorConfig, plain["sensor"], field="sensor"),
            protocol=protocol,
            out_dir=Path(cfg.paths.data_dir) / protocol.name,
            cache_dir=Path(cfg.paths.cache_dir) / "simulate",
            meta=plain,
            progress=bool(cfg.progress),
        )
        summary = generation_summary(result, protocol, time.perf_counter() - t0)
        split = {"train": result.train, "test": result.test}[str(cfg.figure.split)]
        fig = capture_figure(split, int(cfg.figure.config))
    figure = atomic_savefig(fig, Path(cfg.figure.path), dpi=130)
    summary["figure"] = str(figure)
    write_record(Path(cfg.summary), summary, SIMULATE_HEADLINE)
    _track(tracker, cfg, plain, summary)
    return summary


def _track(
    tracker: Tracker | None, cfg: DictConfig, plain: dict[str, Any], summary: dict[str, Any]
) -> None:
    """One ``simulate`` run from the stage's start: params, metrics, figure and summary."""
    if tracker is None:
        return
    tags = {
        T.STAGE: "simulate",
        T.DATA: summary["data"],
        T.DATA_SHA: summary["data_sha256"],
        T.REUSED: str(summary["reused"]).lower(),
    }
    metrics = metrics_of(summary["counts"], "simulate") | metrics_of(summary["timings"], "simulate")
    name = f"simulate-{summary['data']}"
    with tracker.finishing(tracker.create_run(name, tags, start_time=tracker.opened_ms)) as run_id:
        tracker.log_params(run_id, params_of(plain))
        tracker.log_metrics(run_id, metrics)
        tracker.log_artifacts(run_id, [(summary["figure"], None), (cfg.summary, None)])


@hydra.main(config_path=str(CONF_DIR), config_name="simulate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Console script ``tdcr-simulate``."""
    summary = run(cfg)
    counts = summary["counts"]
    how = "reused" if summary["reused"] else f"{summary['timings']['total_s']:.1f} s"
    print(
        f"tdcr-simulate {summary['data']}: {counts['train_configs']} train + "
        f"{counts['test_configs']} test configurations, {counts['points']} points ({how}); "
        f"figure {summary['figure']}"
    )


if __name__ == "__main__":
    main()
