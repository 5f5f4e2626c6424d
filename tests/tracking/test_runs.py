import mlflow

from tdcr_mdn.tracking.runs import resolve_tracking_uri, setup_mlflow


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
