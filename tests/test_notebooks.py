"""Both notebooks run top to bottom on the nano project; the committed ones hold no outputs."""

from __future__ import annotations

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

from tests.helpers.nano_project import NanoProject, build_nano_project
from tests.helpers.paths import NOTEBOOKS

CELL_TIMEOUT_S = 120


@pytest.fixture(scope="module")
def nano(tmp_path_factory: pytest.TempPathFactory) -> NanoProject:
    return build_nano_project(tmp_path_factory.getbasetemp())


@pytest.fixture(autouse=True)
def inline_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernel inherits the environment: draw figures inline, not with the tests' Agg."""
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")


def _execute(name: str, cwd: Path) -> nbformat.NotebookNode:
    notebook = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = NotebookClient(
        notebook,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(cwd)}},
    )
    client.execute()
    return notebook


def _text(notebook: nbformat.NotebookNode) -> str:
    parts = []
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            parts.append(output.get("text", ""))
            parts.append(output.get("data", {}).get("text/plain", ""))
    return "\n".join(parts)


def _images(notebook: nbformat.NotebookNode) -> int:
    return sum(
        "image/png" in output.get("data", {})
        for cell in notebook.cells
        for output in cell.get("outputs", [])
    )


@pytest.mark.parametrize("name", sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")))
def test_committed_notebooks_have_no_outputs(name: str) -> None:
    notebook = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(notebook)
    for i, cell in enumerate(notebook.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name} cell {i}"


def test_explore_dataset(nano: NanoProject, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TDCR_SPLIT", str(nano.root / "data" / "nano" / "train"))
    notebook = _execute("01_explore_dataset.ipynb", nano.root)
    text = _text(notebook)
    assert "6 configurations, 4 tendons" in text
    assert _images(notebook) >= 3


def _project_folder(root: Path) -> Path:
    """``root`` marked as a project root (``dvc.yaml``, ``conf/``) with a ``notebooks/``."""
    (root / "conf").mkdir(parents=True, exist_ok=True)
    (root / "dvc.yaml").touch()
    (root / "notebooks").mkdir(exist_ok=True)
    return root / "notebooks"


def test_results_from_mlflow(nano: NanoProject, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run from the notebook's own folder with no URI set: the root's store is read and no
    ``mlflow.db`` appears beside the notebook."""
    monkeypatch.setenv("TDCR_PROJECT", "tdcr-mdn-adhoc")  # the nano project's runs are ad hoc
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    folder = _project_folder(nano.root)
    notebook = _execute("02_results.ipynb", folder)
    text = _text(notebook)
    assert not (folder / "mlflow.db").exists()
    assert f"store sqlite:///{nano.root / 'mlflow.db'}" in text
    assert nano.evaluation["run_id"] in text
    assert f"({nano.sweep['parent_run_id']}): 2 children" in text
    assert f"calibration error {nano.evaluation['calibration_error']:.3f}" in text
    assert _images(notebook) >= 2  # NLL against K, reliability diagram


def test_results_never_create_a_store(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A relative SQLite URI is taken from the project root; a store that is not there is
    an error naming it, and no empty ``mlflow.db`` is left anywhere."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "sqlite:///mlflow.db")
    folder = _project_folder(tmp_path)
    with pytest.raises(
        CellExecutionError, match=re.escape(f"no MLflow store at {tmp_path / 'mlflow.db'}")
    ):
        _execute("02_results.ipynb", folder)
    assert not list(tmp_path.rglob("mlflow.db"))
