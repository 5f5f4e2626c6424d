"""``tdcr-bench <target>``: run one benchmark, print a table, write JSON, log to MLflow.

``conf/bench/<target>.yaml`` names its benchmark function in a ``run`` block
(``_target_``) with the function's knobs and the context it needs (``robot: ${robot}``);
the function returns a list of records. A ``run`` block with a ``client`` key gets the
MLflow client of this command's tracker there (None without tracking). ``tdcr-bench
robot`` is short for ``tdcr-bench bench=robot``; any other Hydra override may follow.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.bench.measure import format_table, gemm_peaks, machine_info
from tdcr_mdn.cli import CONF_DIR, register_configs
from tdcr_mdn.config import path_name, to_plain
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.io import atomic_write_json
from tdcr_mdn.robot.config import RobotSpec
from tdcr_mdn.sim.hysteresis import HysteresisConfig
from tdcr_mdn.sim.sensor import SensorConfig
from tdcr_mdn.threads import compute_threads
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import Tracker, params_of, record_metrics

# the schemas of the config groups this app composes
register_configs(
    robot=RobotSpec, uncertainty=HysteresisConfig, sensor=SensorConfig, data=DataPreset
)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Run the benchmark of ``cfg.bench`` on each thread count of ``cfg.threads``; return
    the report written to ``<paths.reports_dir>/bench/<name>.json`` (``target``,
    ``machine``, ``records``, each record with the ``threads`` it ran on; the fp32 and
    fp64 GEMM peaks of each thread count among them, ``case: gemm_peak``)."""
    name = path_name("bench.name", str(cfg.bench.name))
    tracker = Tracker.from_config(cfg.tracking)
    context = {"client": tracker.client if tracker else None} if "client" in cfg.bench.run else {}
    # built as a partial and called here, so a benchmark's own errors reach the user as
    # they are (Hydra would wrap them in an InstantiationException)
    benchmark = instantiate(cfg.bench.run, _partial_=True, **context)
    records = []
    for threads in thread_counts(cfg.threads):
        with compute_threads(threads) as in_effect:
            # every record says the thread count it ran on, so runs sit side by side
            # the measured GEMM peak in the same run, to judge the figures against
            found = benchmark() + (gemm_peaks(int(cfg.gemm_size)) if cfg.gemm_size else [])
            records += [{**r, "threads": in_effect} for r in found]
    report = {"target": name, "machine": machine_info(), "records": records}
    print(f"\ntdcr-bench {name}\n" + format_table(records))
    out = Path(cfg.paths.reports_dir) / "bench" / f"{name}.json"
    atomic_write_json(out, report)
    print(f"\nwritten {out}")
    if tracker is not None:
        _log_run(tracker, cfg, report, out)
    return report


def thread_counts(value: Any) -> list[int | None]:
    """``threads`` as the list of thread counts to run on: one count (or null, the
    libraries' default) or a list of counts, e.g. ``[1, 2]`` for 1 and 2 side by side."""
    value = to_plain(value)
    counts = value if isinstance(value, list) else [value]
    ok = all(
        c is None or (isinstance(c, int) and not isinstance(c, bool) and c >= 1) for c in counts
    )
    if not counts or not ok or len(set(counts)) < len(counts):
        raise ValueError(
            f"threads={value!r}: allowed is a positive integer, null, or a list of distinct "
            "positive integers (e.g. [1, 2])"
        )
    return counts


def _log_run(tracker: Tracker, cfg: DictConfig, report: dict[str, Any], out: Path) -> None:
    """One MLflow run: the benchmark's config and machine as params, its records as
    metrics ``bench/<string fields>/b<batch>/<field>``, the JSON report as artifact."""
    name = report["target"]
    bench = OmegaConf.to_container(cfg.bench, resolve=True)
    bench["run"].pop("client", None)
    plain = {"threads": to_plain(cfg.threads), "machine": report["machine"], "bench": bench}
    tags = {T.STAGE: "bench", T.BENCH: name}
    run_id = tracker.create_run(f"bench-{name}", tags, start_time=tracker.opened_ms)
    with tracker.finishing(run_id):
        tracker.log_params(run_id, {"bench": name, **params_of(plain)})
        tracker.log_metrics(run_id, record_metrics(report["records"], "bench"))
        tracker.log_artifacts(run_id, [(out, None)])


@hydra.main(config_path=str(CONF_DIR), config_name="bench", version_base="1.3")
def _hydra_main(cfg: DictConfig) -> None:
    run(cfg)


def shorthand_argv(argv: list[str]) -> list[str]:
    """Turn ``tdcr-bench robot ...`` into ``tdcr-bench bench=robot ...``."""
    if len(argv) > 1 and "=" not in argv[1] and not argv[1].startswith("-"):
        return [argv[0], f"bench={argv[1]}", *argv[2:]]
    return argv


def main() -> None:
    """Console script ``tdcr-bench``."""
    sys.argv = shorthand_argv(sys.argv)
    _hydra_main()


if __name__ == "__main__":
    main()
