import json

import pytest
from omegaconf import OmegaConf

from tdcr_mdn.cli import bench


def fake_benchmark(cfg):
    return [
        {"case": "a", "batch": 1, "configs_per_s": 10.0, "seconds_per_config": 0.1},
        {"case": "a", "batch": 100, "configs_per_s": 1.5e5, "seconds_per_config": 6.7e-6},
    ]


def test_shorthand_argv():
    assert bench.shorthand_argv(["tdcr-bench", "robot", "threads=1"]) == [
        "tdcr-bench",
        "bench=robot",
        "threads=1",
    ]
    assert bench.shorthand_argv(["tdcr-bench", "bench=mdn"]) == ["tdcr-bench", "bench=mdn"]
    assert bench.shorthand_argv(["tdcr-bench", "--help"]) == ["tdcr-bench", "--help"]


def test_table_and_metrics():
    records = fake_benchmark(None)
    table = bench.format_table(records).splitlines()
    assert table[0].split() == ["case", "batch", "configs_per_s", "seconds_per_config"]
    assert len(table) == 4
    metrics = bench.metric_items(records)
    assert metrics["bench/a/b100/configs_per_s"] == 1.5e5
    assert "bench/a/b1/batch" not in metrics


def test_load_target_rejects_bad_spec():
    with pytest.raises(ValueError, match=r"package\.module:function"):
        bench.load_target("no_colon")


def test_run_writes_report_and_logs(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    cfg = OmegaConf.create(
        {
            "threads": None,
            "bench": {"name": "fake", "target": f"{__name__}:fake_benchmark"},
            "paths": {"reports_dir": str(tmp_path / "reports")},
            "tracking": {
                "enabled": True,
                "uri": f"sqlite:///{tmp_path}/m.db",
                "experiment": "bench-test",
                "artifact_location": str(tmp_path / "art"),
            },
        }
    )
    bench.run(cfg)
    report = json.loads((tmp_path / "reports" / "bench" / "fake.json").read_text())
    assert report["records"] == fake_benchmark(None)
    assert report["machine"]["cpu_count"] >= 1
    import mlflow

    runs = mlflow.search_runs(experiment_names=["bench-test"])
    assert len(runs) == 1
    assert runs["metrics.bench/a/b1/configs_per_s"].iloc[0] == 10.0
