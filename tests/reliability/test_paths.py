"""Names that become parts of paths never lead outside the output folders (issue 11).

Task names from task files, report names, benchmark names, environment, objective and
split names pass through ``tdcr_mdn.config.path_name``; a report folder is replaced only
when it holds what a report writes.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tdcr_mdn.cli import bench as bench_cli
from tdcr_mdn.config import build, path_name
from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.evaluation.report import _clear_report_folder, output_name
from tdcr_mdn.planning.study import study_records
from tdcr_mdn.planning.tasks import Task, load_tasks
from tests.helpers.configs import compose_config

BAD_NAMES = ["..", ".", "../evil", "/tmp/evil", "a/b", "a\\b", "", ".hidden", "x" * 200, "a..b"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_name_that_could_leave_its_folder_is_refused_naming_the_field(name: str) -> None:
    with pytest.raises(ValueError, match=r"task name=.*not allowed as a name"):
        path_name("task name", name)


@pytest.mark.parametrize("name", ["k03", "eval_k03", "collapse", "task007", "n_components", "a.b"])
def test_ordinary_names_pass(name: str) -> None:
    assert path_name("x", name) == name


def test_a_task_file_naming_a_task_with_a_path_is_refused_naming_the_file_and_row(
    tmp_path: Path,
) -> None:
    # the record of task '../../evil' would be written two folders above the plan's output
    file = tmp_path / "tasks.json"
    file.write_text(json.dumps([{"name": "../../evil", "start": [0] * 4, "goal": [0.01] * 4}]))
    with pytest.raises(ValueError, match=r"tasks\.json, task 0 .*not allowed as a name"):
        load_tasks(file, 4)
    csv_file = tmp_path / "tasks.csv"
    header = "name," + ",".join(f"start_{k}" for k in range(4))
    header += "," + ",".join(f"goal_{k}" for k in range(4))
    csv_file.write_text(header + "\n/tmp/evil," + ",".join(["0"] * 8) + "\n")
    with pytest.raises(ValueError, match=r"tasks\.csv, row 2 .*not allowed as a name"):
        load_tasks(csv_file, 4)
    with pytest.raises(ValueError, match="task name"):
        Task("../x", start=[0.0] * 4, goal=[0.0] * 4)


def test_task_files_with_a_bom_load_and_utf16_is_refused_naming_the_file(tmp_path: Path) -> None:
    header = "name," + ",".join(f"start_{k}" for k in range(4))
    header += "," + ",".join(f"goal_{k}" for k in range(4))
    text = header + "\nt1," + ",".join(["0"] * 8) + "\n"
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert [t.name for t in load_tasks(bom, 4)] == ["t1"]
    wide = tmp_path / "wide.csv"
    wide.write_bytes(text.encode("utf-16"))
    with pytest.raises(
        ValueError, match=r"tasks file .*wide\.csv: text encoded as UTF-16.*expected UTF-8"
    ):
        load_tasks(wide, 4)


@pytest.mark.parametrize("name", ["..", "."])
def test_a_report_name_of_dots_is_refused(name: str) -> None:
    # before: '..' passed the old name check, and the report then removed <out_dir>/..
    with pytest.raises(ValueError, match=r"outputs\.name"):
        output_name(name, None)


def test_a_report_folder_holding_other_files_is_not_removed(tmp_path: Path) -> None:
    folder = tmp_path / "eval"
    (folder / "tables").mkdir(parents=True)
    (folder / "my_notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"eval: not an evaluation report folder.*my_notes"):
        _clear_report_folder(folder)
    assert (folder / "my_notes.txt").read_text() == "mine"
    (folder / "my_notes.txt").unlink()
    (folder / "tables" / "old.json").write_text("{}")
    _clear_report_folder(folder)  # a report's own folder is replaced
    assert not (folder / "tables").exists()


def test_the_study_refuses_environment_objective_and_task_names_with_paths(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="envs"):
        study_records(tmp_path, "robot", ["../../etc"])
    with pytest.raises(ValueError, match="objective"):
        study_records(tmp_path, "../robot", ["cavity"])
    folder = tmp_path / "robot" / "cavity"
    folder.mkdir(parents=True)
    (folder / "tasks.json").write_text(json.dumps({"tasks": [{"name": "../../../x"}]}))
    with pytest.raises(ValueError, match=r"tasks\.json: task name"):
        study_records(tmp_path, "robot", ["cavity"])


def test_a_benchmark_name_with_a_path_is_refused_before_anything_runs(tmp_path: Path) -> None:
    cfg = compose_config(
        "bench", "bench=mdn", "bench.name=../../evil", f"paths.root_dir={tmp_path}"
    )
    with pytest.raises(ValueError, match=r"bench\.name='\.\./\.\./evil'"):
        bench_cli.run(cfg)
    assert not any(tmp_path.parent.parent.glob("evil*"))


def test_a_data_set_name_with_a_path_is_refused_when_the_preset_is_built() -> None:
    # the data set is written to <paths.data_dir>/<data.name>/{train,test}
    cfg = compose_config("simulate", "data=nano", "data.name=../../elsewhere")
    with pytest.raises(ValueError, match=r"data\.name='\.\./\.\./elsewhere'"):
        build(DataPreset, cfg.data, field="data")


def test_job_and_sweep_names_never_leave_the_models_folder(tmp_path: Path) -> None:
    from omegaconf import OmegaConf

    from tdcr_mdn.training.job import job_name
    from tdcr_mdn.training.sweep import ParentRun, start_parent

    swept = ["model.n_components", "model.hidden_sizes", "data.root"]
    parent = ParentRun(key="x", sweep_name="s", swept_keys=swept)
    cfg = OmegaConf.create(
        {"model": {"n_components": 3, "hidden_sizes": [64, 64]}, "data": {"root": "../../x"}}
    )
    # a swept value with separators or brackets is folded into one safe folder name
    assert job_name(cfg, parent) == "k03-hidden_sizes=_64_64_-root=____x"
    for bad in ("abc", 0, True, 2.5):
        cfg.model.n_components = bad
        with pytest.raises(ValueError, match=r"model.n_components=.*allowed is an integer >= 1"):
            job_name(cfg, None)
    cfg = OmegaConf.create({"sweep_name": "../elsewhere", "tracking": {"enabled": False}})
    with pytest.raises(ValueError, match=r"sweep_name='../elsewhere': not allowed as a name"):
        start_parent(cfg, [])
