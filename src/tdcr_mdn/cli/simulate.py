"""``tdcr-simulate``: the simulated lab writes ``<paths.data_dir>/<data.name>/{train,test}``.

One MLflow run per call (flattened config as params; counts, dropped configurations and
timings as metrics; the Fig. 3-style figure; tagged with the data set's sha256). Work already
done is skipped: finished shards come from the cache, and finished splits generated with the
same configuration are kept as they are.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.data import DataSplit
from tdcr_mdn.io import atomic_savefig, atomic_write_json
from tdcr_mdn.threads import torch_threads


def dataset_sha256(*splits: DataSplit) -> str:
    """sha256 over the splits' ``meta.json`` files (which hold the sha256 of every array)."""
    h = hashlib.sha256()
    for split in splits:
        h.update((Path(split.path) / "meta.json").read_bytes())
    return h.hexdigest()


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts/lists as ``{"a.b.0": value}``."""
    if isinstance(tree, Mapping):
        items = tree.items()
    elif isinstance(tree, list | tuple):
        items = enumerate(tree)
    else:
        return {prefix: tree}
    out: dict[str, Any] = {}
    for key, value in items:
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def run(cfg: DictConfig) -> dict[str, Any]:
    """Generate (or reuse) the data set of ``cfg.data``; write the figure and summary."""
    with torch_threads(cfg.get("threads")):
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    from tdcr_mdn.robot import TendonRobot
    from tdcr_mdn.sim.figures import capture_figure
    from tdcr_mdn.sim.hysteresis import HysteresisConfig
    from tdcr_mdn.sim.protocol import ProtocolConfig, generate_dataset
    from tdcr_mdn.sim.sensor import SensorConfig

    plain = {
        group: OmegaConf.to_container(cfg[group], resolve=True)
        for group in ("robot", "uncertainty", "sensor", "data")
    }
    protocol = ProtocolConfig.from_config(plain["data"])
    robot = TendonRobot.from_config(cfg.robot)
    t0 = time.perf_counter()
    result = generate_dataset(
        robot,
        hysteresis=HysteresisConfig.from_config(plain["uncertainty"]),
        sensor=SensorConfig.from_config(plain["sensor"]),
        protocol=protocol,
        out_dir=Path(cfg.paths.data_dir) / protocol.name,
        cache_dir=Path(cfg.paths.cache_dir) / "simulate",
        meta=plain,
        progress=bool(cfg.progress),
    )
    seconds = time.perf_counter() - t0
    split = {"train": result.train, "test": result.test}[str(cfg.figure.split)]
    fig = capture_figure(split, int(cfg.figure.config))
    figure = atomic_savefig(fig, Path(cfg.figure.path), dpi=130)
    n_points = result.train.n_points + result.test.n_points
    n_configs = result.train.n_configs + result.test.n_configs
    captures = n_configs * protocol.n_starts
    summary = {
        "data": protocol.name,
        "data_sha256": dataset_sha256(result.train, result.test),
        "reused": result.reused,
        "cache_key": result.cache_key,
        "counts": {
            **result.counts,
            "train_configs": result.train.n_configs,
            "test_configs": result.test.n_configs,
            "points": n_points,
            "points_per_capture": n_points / max(captures, 1),
        },
        "timings": {**result.timings, "total_s": seconds},
        "figure": str(figure),
    }
    if not result.reused:
        summary["timings"]["configs_per_s"] = n_configs / seconds
        summary["timings"]["points_per_s"] = n_points / seconds
    atomic_write_json(Path(cfg.summary), summary)
    if cfg.tracking.enabled:
        _log_mlflow(cfg, plain, summary, figure)
    return summary


def _log_mlflow(cfg: DictConfig, plain: dict, summary: dict, figure: Path) -> None:
    import mlflow

    from tdcr_mdn.tracking.runs import setup_mlflow

    setup_mlflow(cfg.tracking.uri, cfg.tracking.experiment, cfg.tracking.artifact_location)
    tags = {
        "stage": "simulate",
        "data": summary["data"],
        "data_sha256": summary["data_sha256"],
        "reused": str(summary["reused"]).lower(),
    }
    with mlflow.start_run(run_name=f"simulate-{summary['data']}", tags=tags):
        mlflow.log_params({k: str(v)[:6000] for k, v in flatten(plain).items()})
        metrics = {f"simulate/{k}": float(v) for k, v in summary["counts"].items()}
        metrics.update({f"simulate/{k}": float(v) for k, v in summary["timings"].items()})
        mlflow.log_metrics(metrics)
        mlflow.log_artifact(str(figure))
        mlflow.log_artifact(str(cfg.summary))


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
