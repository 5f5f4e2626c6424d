import math

import mlflow
import pytest

from tdcr_mdn.tracking import tags as T
from tdcr_mdn.tracking.runs import (
    METRIC_CHUNK,
    PARAM_CHUNK,
    Tracker,
    flatten,
    metrics_of,
    params_of,
    record_metrics,
    resolve_tracking_uri,
    setup_mlflow,
)


def test_setup_mlflow_creates_sqlite_store_with_explicit_artifacts(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    exp_id = setup_mlflow(f"sqlite:///{tmp_path}/db/m.db", "exp", str(tmp_path / "art"))
    assert (tmp_path / "db" / "m.db").exists()
    exp = mlflow.get_experiment(exp_id)
    assert exp.artifact_location == (tmp_path / "art").resolve().as_uri()
    assert setup_mlflow(f"sqlite:///{tmp_path}/db/m.db", "exp", None) == exp_id  # idempotent


def test_environment_variable_wins(monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:5000")
    assert resolve_tracking_uri("sqlite:///x.db") == "http://127.0.0.1:5000"


# ---------------------------------------------------------------------- the tracker
def test_disabled_tracking_gives_no_tracker():
    disabled = {"enabled": False, "uri": "sqlite:///x.db", "experiment": "e"}
    assert Tracker.from_config(disabled) is None


def test_find_or_create_resumes_the_run_with_the_same_key(tracker, tmp_path):
    run_id, created = tracker.find_or_create("job", {T.JOB_KEY: "abc"}, tags={T.STAGE: "train"})
    assert created
    tracker.finish(run_id)
    again, created = tracker.find_or_create("job", {T.JOB_KEY: "abc"}, lock=tmp_path / "lock")
    assert (again, created) == (run_id, False)
    run = tracker.client.get_run(run_id)
    assert run.info.status == "RUNNING" and run.data.tags[T.STAGE] == "train"
    other, created = tracker.find_or_create("job", {T.JOB_KEY: "xyz"})
    assert created and other != run_id


def test_children_are_found_under_their_parent_only(tracker):
    parent = tracker.create_run("sweep", {T.PARENT_KEY: "p"})
    child, _ = tracker.find_or_create("k01", {T.JOB_KEY: "j"}, parent_id=parent)
    assert tracker.tags(child)[T.MLFLOW_PARENT] == parent
    # the same key outside the parent is another run; inside, the same
    top, created = tracker.find_or_create("k01", {T.JOB_KEY: "j"}, top_level=True)
    assert created and top != child
    assert tracker.find_or_create("k01", {T.JOB_KEY: "j"}, parent_id=parent) == (child, False)
    assert [r.info.run_id for r in tracker.find_runs({T.JOB_KEY: "j"}, top_level=True)] == [top]


def test_tag_values_used_as_keys_may_not_break_the_filter(tracker):
    with pytest.raises(ValueError, match="may not contain"):
        tracker.find_runs({T.JOB_KEY: "it's"})


def test_params_are_logged_once_and_never_changed(tracker):
    run_id = tracker.create_run("p", {})
    params = {f"p{i:03d}": i for i in range(PARAM_CHUNK + 30)}  # more than one batch
    tracker.log_params(run_id, params)
    tracker.log_params(run_id, {"p000": 0, "new": "x" * 7000})  # known value: no error
    have = tracker.client.get_run(run_id).data.params
    assert len(have) == PARAM_CHUNK + 31 and len(have["new"]) == 6000
    with pytest.raises(ValueError, match=r"different values for \['p001'\]"):
        tracker.log_params(run_id, {"p001": 99})


def test_metrics_curves_points_and_artifacts(tracker, tmp_path):
    run_id = tracker.create_run("m", {})
    many = {f"m/{i}": float(i) for i in range(METRIC_CHUNK + 7)}
    tracker.log_metrics(run_id, {**many, "bad": math.nan, "inf": math.inf}, step=3)
    data = tracker.client.get_run(run_id).data
    assert len(data.metrics) == METRIC_CHUNK + 7 and "bad" not in data.metrics
    tracker.log_curve(run_id, "curve", [0.5, 0.25, math.nan], steps=[10, 20, 30])
    history = tracker.client.get_metric_history(run_id, "curve")
    assert sorted((m.step, m.value) for m in history) == [(10, 0.5), (20, 0.25)]
    tracker.log_points(run_id, [("a", 1.0, 1), ("a", 2.0, 2), ("b", 3.0, 5)])
    assert [m.step for m in tracker.client.get_metric_history(run_id, "a")] == [1, 2]
    (tmp_path / "f.txt").write_text("x")
    tracker.log_artifacts(run_id, [(tmp_path / "f.txt", "files"), (tmp_path / "nope", None)])
    tracker.log_dict(run_id, {"k": 1}, "d.json")
    paths = {a.path for a in tracker.client.list_artifacts(run_id)}
    assert paths == {"files", "d.json"}
    tracker.finish(run_id, "FAILED")
    assert tracker.client.get_run(run_id).info.status == "FAILED"


def test_a_metric_history_replays_into_another_run_once(tracker):
    source = tracker.create_run("trained", {})
    tracker.log_points(source, [("val", 3.0, 0), ("val", 2.0, 1), ("val", 1.5, 2), ("lr", 0.1, 0)])
    history = tracker.metric_history(source)
    assert [p[:2] for p in history["val"]] == [(0, 3.0), (1, 2.0), (2, 1.5)]
    target = tracker.create_run("copy", {})
    assert tracker.log_history(target, {"val": history["val"][:1]}) == 1  # a partial copy
    assert tracker.log_history(target, history) == 3  # is completed
    assert tracker.metric_history(target) == history  # steps, values and timestamps
    assert tracker.log_history(target, history) == 0  # nothing twice


# ---------------------------------------------------------------------- flattening
def test_flatten_enters_mappings_and_lists_of_mappings():
    tree = {"a": {"b": 1, "c": [1, 2]}, "d": [{"e": 1}, {"e": 2}], "f": None}
    assert flatten(tree) == {"a.b": 1, "a.c": [1, 2], "d.0.e": 1, "d.1.e": 2, "f": None}
    assert flatten(tree, sep="/")["d/1/e"] == 2


def test_params_metrics_and_records(tracker):
    assert params_of({"a": [0.1, 0.2], "b": {"c": True}}) == {"a": "[0.1, 0.2]", "b.c": "True"}
    summary = {"n": 3, "ok": True, "bound": {"bo": {"mean": 0.5, "median": None}}, "x": "s"}
    assert metrics_of(summary, "plan") == {
        "plan/n": 3.0,
        "plan/ok": 1.0,
        "plan/bound/bo/mean": 0.5,
    }
    records = [
        {"case": "mdn", "path": "numpy", "batch": 1, "us": 2.5, "ok": True, "nan": math.nan},
        {"case": "summary", "speedup": 100},
        {"case": "model", "source": "given: models/k03-depth=2/mdn.pt (v1)", "n": 3},
    ]
    assert record_metrics(records, "bench") == {
        "bench/mdn/numpy/b1/us": 2.5,
        "bench/summary/speedup": 100.0,
        "bench/model/given: models/k03-depth_2/mdn.pt _v1_/n": 3.0,
    }
    run_id = tracker.create_run("names", {})
    tracker.log_metrics(run_id, record_metrics(records, "bench"))  # MLflow accepts the names
    assert len(tracker.client.get_run(run_id).data.metrics) == 3


def test_one_tag_vocabulary():
    names = {k: v for k, v in vars(T).items() if k.isupper()}
    assert len(set(names.values())) == len(names), "two constants share a tag"
    for key, value in names.items():
        assert value.startswith("tdcr.") or key.startswith("MLFLOW_"), (key, value)
