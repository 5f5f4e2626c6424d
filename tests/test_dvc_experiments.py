"""DVC's experiment workflow on a copy of the repository (nothing heavy runs).

A fresh clone has the code and configs but no data: ``dvc exp run --dry`` must show what
would run, ``-S <stage>.<key>=<value>`` (params.yaml) must change that stage's command,
``--queue`` must queue, and the default remote must carry outputs between clones.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from tests.helpers.dvc_repo import dvc, fresh_clone, run
from tests.helpers.paths import REPO_ROOT


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fresh_clone(tmp_path_factory.mktemp("dvc"))


def _files(repo: Path) -> set[str]:
    return {str(p.relative_to(repo)) for p in repo.rglob("*") if ".git" not in p.parts}


def test_a_dry_run_in_a_fresh_clone_shows_every_stage(clone: Path) -> None:
    before = {f for f in _files(clone) if not f.startswith(".dvc")}
    out = dvc(clone, "exp", "run", "--dry", "--force-downstream")
    stages = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]
    for name in stages:
        assert f"Running stage '{name}'" in out
    assert "tdcr-plan env=cavity tasks.n_tasks=6 " in out  # params.yaml rendered
    assert not (clone / "data").exists()  # nothing ran: no stage wrote a file
    assert {f for f in _files(clone) if not f.startswith(".dvc")} == before


def test_a_plain_dry_run_works_once_the_inputs_are_there(tmp_path: Path) -> None:
    """As after ``dvc pull``: every stage's inputs in the workspace (here placeholders), a
    plain ``dvc repro --dry`` shows the stages (without them a dry run stops at the first
    missing input, DVC issue 9818, hence ``--force-downstream`` in a fresh clone)."""
    repo = fresh_clone(tmp_path)
    stages = yaml.safe_load((repo / "dvc.yaml").read_text())["stages"]
    for dep in {str(d) for s in stages.values() for d in s["deps"]}:
        if not (repo / dep).exists():
            path = repo / dep
            if path.suffix:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text("placeholder")
            else:
                path.mkdir(parents=True)
                (path / "placeholder").write_text("placeholder")
    out = dvc(repo, "repro", "--dry")
    assert all(f"Running stage '{name}'" in out for name in stages)


def test_set_param_changes_the_stage_command(clone: Path) -> None:
    out = dvc(
        clone, "exp", "run", "--dry", "--force-downstream", "-S", "plan.tasks.n_tasks=2",
        "-S", "train.model.width=64", "-S", "train.model.n_components=3",
    )  # fmt: skip
    assert " tasks.n_tasks=2 " in out and " tasks.n_tasks=6 " not in out
    assert " model.width=64 " in out and "'model.n_components=3'" in out
    assert "n_tasks: 6" in (clone / "params.yaml").read_text()  # a dry run changes nothing


def test_queue_holds_the_experiment_with_its_params(clone: Path) -> None:
    dvc(clone, "exp", "run", "--queue", "-S", "train_risk.actuation.n_components=2,3")
    try:
        status = dvc(clone, "queue", "status")
        assert status.count("Queued") == 2  # a sweep of -S values: one experiment each
    finally:
        dvc(clone, "queue", "remove", "--all")


def test_the_default_remote_carries_outputs_between_clones(tmp_path: Path) -> None:
    """The project's .dvc/config: push from one clone to the default remote (a folder beside
    the clone), pull into another."""
    first = tmp_path / "first"
    first.mkdir()
    run(first, "git", "init", "-q")
    dvc(first, "init", "-q")
    shutil.copy2(REPO_ROOT / ".dvc" / "config", first / ".dvc" / "config")
    dvc(first, "stage", "add", "-n", "tiny", "-o", "models/tiny.txt", "echo 42 > models/tiny.txt")
    (first / "models").mkdir()
    dvc(first, "repro")
    run(first, "git", "add", "-A")
    run(first, "git", "commit", "-qm", "tiny")
    assert "1 file pushed" in dvc(first, "push")
    assert (tmp_path / "tdcr-dvc-remote" / "files").is_dir()  # ../tdcr-dvc-remote of the clone

    second = tmp_path / "second"
    run(tmp_path, "git", "clone", "-q", str(first), str(second))
    assert not (second / "models" / "tiny.txt").exists()
    dvc(second, "pull")
    assert (second / "models" / "tiny.txt").read_text() == "42\n"
