"""``tdcr-bench <target>``: run one benchmark, print a table, write JSON, log to MLflow.

Targets are config files ``conf/bench/<target>.yaml`` whose ``target`` names a
``run_benchmark(cfg) -> list[dict]`` function. ``tdcr-bench robot`` is short for
``tdcr-bench bench=robot``; any other Hydra override may follow.
"""

from __future__ import annotations

import importlib
import math
import os
import platform
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.cli import CONF_DIR
from tdcr_mdn.io import atomic_write_json
from tdcr_mdn.threads import torch_threads

BenchFn = Callable[[DictConfig], list[dict[str, Any]]]


def load_target(spec: str) -> BenchFn:
    """Import ``"package.module:function"``."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"bench.target={spec!r}: expected 'package.module:function'")
    return getattr(importlib.import_module(module_name), attr)


def machine_info() -> dict[str, Any]:
    """What the figures were measured on."""
    import torch

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
    }


def format_table(records: Sequence[dict[str, Any]]) -> str:
    """Render records as a fixed-width text table (columns in first-seen order)."""
    if not records:
        return "(no records)"
    columns: list[str] = []
    for record in records:
        columns.extend(k for k in record if k not in columns)

    def cell(value: Any) -> str:
        if isinstance(value, float):
            if value == 0 or math.isnan(value) or 1e-3 <= abs(value) < 1e6:
                return f"{value:.4g}"
            return f"{value:.3e}"
        return "" if value is None else str(value)

    rows = [[cell(r.get(c)) for c in columns] for r in records]
    widths = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)


def metric_items(records: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Flatten records to MLflow metrics ``bench/<id fields>/<numeric field>``.

    The identifying fields of a record are its string values and ``batch``.
    """
    metrics: dict[str, float] = {}
    for record in records:
        ids = [str(v) for k, v in record.items() if isinstance(v, str)]
        if "batch" in record:
            ids.append(f"b{record['batch']}")
        prefix = "/".join(["bench", *ids])
        for key, value in record.items():
            if key == "batch" or isinstance(value, bool) or not isinstance(value, int | float):
                continue
            if math.isfinite(value):
                metrics[f"{prefix}/{key}"] = float(value)
    return metrics


def run(cfg: DictConfig) -> dict[str, Any]:
    """Run the benchmark named by ``cfg.bench``; return the written report."""
    name = str(cfg.bench.name)
    with torch_threads(cfg.get("threads")):
        records = load_target(str(cfg.bench.target))(cfg)
        report = {"target": name, "machine": machine_info(), "records": records}
    print(f"\ntdcr-bench {name}\n" + format_table(records))
    out = Path(cfg.paths.reports_dir) / "bench" / f"{name}.json"
    atomic_write_json(out, report)
    print(f"\nwritten {out}")
    if cfg.tracking.enabled:
        import mlflow

        from tdcr_mdn.tracking.runs import setup_mlflow

        setup_mlflow(cfg.tracking.uri, cfg.tracking.experiment, cfg.tracking.artifact_location)
        with mlflow.start_run(run_name=f"bench-{name}", tags={"stage": "bench", "bench": name}):
            machine = {f"machine.{k}": v for k, v in report["machine"].items()}
            mlflow.log_params({"bench": name, **machine})
            mlflow.log_params(
                {f"bench.{k}": str(v) for k, v in OmegaConf.to_container(cfg.bench).items()}
            )
            mlflow.log_metrics(metric_items(records))
            mlflow.log_artifact(str(out))
    return report


@hydra.main(config_path=str(CONF_DIR), config_name="bench", version_base="1.3")
def _hydra_main(cfg: DictConfig) -> None:
    run(cfg)


def shorthand_argv(argv: list[str]) -> list[str]:
    """Turn ``tdcr-bench robot ...`` into ``tdcr-bench bench=robot ...``."""
    if len(argv) > 1 and "=" not in argv[1] and not argv[1].startswith("-"):
        return [argv[0], f"bench={argv[1]}", *argv[2:]]
    return argv


def main() -> None:
    sys.argv = shorthand_argv(sys.argv)
    _hydra_main()


if __name__ == "__main__":
    main()
