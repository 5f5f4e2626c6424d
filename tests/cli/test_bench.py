import json

import pytest
from hydra.errors import InstantiationException
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from tdcr_mdn.bench.measure import format_table
from tdcr_mdn.cli import bench
from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import record_metrics
from tests.helpers.configs import compose_config


def fake_benchmark(scale=1.0, client="absent"):
    return [
        {"case": "a", "batch": 1, "configs_per_s": 10.0 * scale, "seconds_per_config": 0.1},
        {"case": "a", "batch": 100, "configs_per_s": 1.5e5, "seconds_per_config": 6.7e-6},
        {"case": "client", "given": client is not None and client != "absent"},
    ]


def _cfg(tmp_path, run, *, tracking=True, threads=1, gemm_size=0):
    return OmegaConf.create(
        {
            "threads": threads,
            "gemm_size": gemm_size,
            "bench": {"name": "fake", "run": run},
            "paths": {"reports_dir": str(tmp_path / "reports")},
            "tracking": {
                "enabled": tracking,
                "uri": f"sqlite:///{tmp_path}/m.db",
                "experiment": "bench-test",
                "artifact_location": str(tmp_path / "art"),
            },
        }
    )


def test_shorthand_argv():
    assert bench.shorthand_argv(["tdcr-bench", "robot", "threads=1"]) == [
        "tdcr-bench",
        "bench=robot",
        "threads=1",
    ]
    assert bench.shorthand_argv(["tdcr-bench", "bench=mdn"]) == ["tdcr-bench", "bench=mdn"]
    assert bench.shorthand_argv(["tdcr-bench", "--help"]) == ["tdcr-bench", "--help"]


def test_table_and_metrics():
    records = fake_benchmark()[:2]
    table = format_table(records).splitlines()
    assert table[0].split() == ["case", "batch", "configs_per_s", "seconds_per_config"]
    assert len(table) == 4
    metrics = record_metrics(records, "bench")
    assert metrics["bench/a/b100/configs_per_s"] == 1.5e5
    assert "bench/a/b1/batch" not in metrics


def test_unknown_target_is_named(tmp_path):
    cfg = _cfg(tmp_path, {"_target_": "tdcr_mdn.bench.nowhere.run_benchmark"}, tracking=False)
    with pytest.raises(InstantiationException, match=r"tdcr_mdn\.bench\.nowhere"):
        bench.run(cfg)


def test_run_writes_report_and_logs(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    run = {"_target_": f"{__name__}.fake_benchmark", "scale": 1.0, "client": None}
    report = bench.run(_cfg(tmp_path, run))
    written = json.loads((tmp_path / "reports" / "bench" / "fake.json").read_text())
    assert written == report and report["target"] == "fake"
    assert report["records"][:2] == [{**r, "threads": 1} for r in fake_benchmark()[:2]]
    assert report["records"][2]["given"]  # the tracker's client reached the benchmark
    assert report["machine"]["cpu_count"] >= 1

    client = MlflowClient(f"sqlite:///{tmp_path}/m.db")
    (experiment,) = [e for e in client.search_experiments() if e.name == "bench-test"]
    (logged,) = client.search_runs([experiment.experiment_id])
    assert logged.info.run_name == "bench-fake"
    assert logged.data.tags[T.STAGE] == "bench" and logged.data.tags[T.BENCH] == "fake"
    assert logged.data.metrics["bench/a/b1/t1/configs_per_s"] == 10.0
    assert logged.data.metrics["bench/a/b100/t1/seconds_per_config"] == 6.7e-6
    assert "bench/a/b1/t1/batch" not in logged.data.metrics
    assert "bench/a/b1/t1/threads" not in logged.data.metrics
    assert logged.data.params["bench"] == "fake"
    assert logged.data.params["bench.run.scale"] == "1.0"
    assert "bench.run.client" not in logged.data.params
    assert "machine.cpu_count" in logged.data.params
    artifacts = [a.path for a in client.list_artifacts(logged.info.run_id)]
    assert artifacts == ["fake.json"]


def test_run_without_client_key_or_tracking(tmp_path):
    report = bench.run(_cfg(tmp_path, {"_target_": f"{__name__}.fake_benchmark"}, tracking=False))
    assert report["records"][2]["given"] is False
    assert not (tmp_path / "m.db").exists()


def test_robot_target_runs_through_the_command_line(tmp_path):
    cfg = compose_config(
        "bench",
        *bench.shorthand_argv(["tdcr-bench", "robot"])[1:],
        "bench.run.batch_sizes=[2]",
        "bench.run.cases=[tension_noload]",
        "bench.run.repeats=1",
        f"paths.root_dir={tmp_path}",
        "tracking.enabled=false",
        "threads=1",
        "gemm_size=64",
    )
    report = bench.run(cfg)
    record, *peaks = report["records"]
    # the machine's measured fp32 and fp64 GEMM rates come with every run
    assert [(p["case"], p["dtype"], p["threads"]) for p in peaks] == [
        ("gemm_peak", "fp32", 1),
        ("gemm_peak", "fp64", 1),
    ]
    assert all(p["gflops"] > 0 and p["size"] == 64 for p in peaks)
    assert record["case"] == "tension_noload" and record["batch"] == 2
    assert record["threads"] == cfg.threads == 1
    assert json.loads((tmp_path / "reports" / "bench" / "robot.json").read_text()) == report


def test_thread_counts_run_side_by_side(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    run = {"_target_": f"{__name__}.fake_benchmark", "client": None}
    report = bench.run(_cfg(tmp_path, run, threads=[1, 2]))
    assert [r["threads"] for r in report["records"]] == [1, 1, 1, 2, 2, 2]
    assert [r["batch"] for r in report["records"] if "batch" in r] == [1, 100, 1, 100]
    client = MlflowClient(f"sqlite:///{tmp_path}/m.db")
    (experiment,) = [e for e in client.search_experiments() if e.name == "bench-test"]
    (logged,) = client.search_runs([experiment.experiment_id])
    for threads in (1, 2):  # one metric per thread count, never one over the other
        assert logged.data.metrics[f"bench/a/b100/t{threads}/configs_per_s"] == 1.5e5
    assert logged.data.params["threads"] == "[1, 2]"


@pytest.mark.parametrize("threads", [0, -1, [1, 1], [], "two", [1, True], 1.5])
def test_bad_thread_counts_are_refused_naming_the_key(tmp_path, threads):
    run = {"_target_": f"{__name__}.fake_benchmark"}
    with pytest.raises(ValueError, match=r"threads=.*allowed is a positive integer, null"):
        bench.run(_cfg(tmp_path, run, tracking=False, threads=threads))
