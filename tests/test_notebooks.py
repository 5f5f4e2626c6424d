"""Both notebooks run top to bottom on the nano project; the committed ones hold no outputs."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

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


def test_results_from_mlflow(nano: NanoProject, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TDCR_PROJECT", "tdcr-mdn-adhoc")  # the nano project's runs are ad hoc
    monkeypatch.setenv("MLFLOW_TRACKING_URI", nano.tracking_uri)
    notebook = _execute("02_results.ipynb", nano.root)
    text = _text(notebook)
    assert nano.evaluation["run_id"] in text
    assert f"({nano.sweep['parent_run_id']}): 2 children" in text
    assert f"calibration error {nano.evaluation['calibration_error']:.3f}" in text
    assert _images(notebook) >= 2  # NLL against K, reliability diagram
