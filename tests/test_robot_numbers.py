"""The README's two-robot block is written from both robots' outputs (synthetic here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tdcr_mdn.robot_numbers import BENCH, END, SECOND, SOURCES, START, update_readme
from tests.helpers.paths import REPO_ROOT


def _write(path: Path, obj: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def _robot(folder: Path, selected: int, base: float, dead_at: int | None = None) -> None:
    jobs = {
        f"k{k:02d}": {
            "n_components": k,
            "val_nll": base - 0.01 * min(k, selected),
            "test_nll": base + 0.02,
            "collapsed": dead_at is not None and k >= dead_at,
            "selected": k == selected,
            "val_mode": {"effective_k": 0.9 * k, "dead_fraction": 0.1 if k == 10 else 0.0},
        }
        for k in range(1, 11)
    }
    _write(folder / SOURCES["sweep"], {"jobs": jobs, "selection": {
        "job": f"k{selected:02d}", "n_components": selected}})  # fmt: skip
    _write(folder / SOURCES["sweep_headline"], {"jobs_stopped_by_cap": 0})
    _write(folder / SOURCES["eval"], {
        "nll": base, "cosserat_nll": base + 0.3, "constant_curvature_nll": base + 1.5,
        "calibration_error": 0.04, "oracle_gap_cross_fitted": 0.1, "tip_error_mm": 2.5,
        "cosserat_tip_error_mm": 1.7})  # fmt: skip
    _write(folder / SOURCES["data"], {"train_configs": 896, "test_configs": 64,
                                      "points_per_capture": 863.3})  # fmt: skip


def _bench(path: Path, rate: float) -> None:
    records = [
        {
            "case": "displacement_gravity",
            "batch": b,
            "threads": t,
            "configs_per_s": rate * b**0.5 * t,
        }
        for b in (1, 100)
        for t in (1, 2)
    ]
    _write(path, {"records": [*records, {"case": "gemm_peak", "threads": 1}]})


def test_the_block_sets_both_robots_side_by_side(tmp_path):
    reports = tmp_path / "reports"
    _robot(reports, selected=9, base=-9.6)
    _robot(reports / SECOND, selected=4, base=-7.5, dead_at=10)
    _bench(reports / SECOND / BENCH[SECOND], 3000.0)
    _bench(reports / SECOND / BENCH["reference"], 5000.0)
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{START}\nold\n{END}\nafter\n")
    block = update_readme(readme, reports)
    text = readme.read_text()
    assert text.startswith("intro\n") and text.endswith("after\n") and "\nold\n" not in text
    assert "| selected K | 9 | 4 |" in block
    assert "| first K with a collapsed component | none up to K = 10 | K = 10 |" in block
    assert "| NLL gain from K = 1 to the selected K (validation) | 0.080 | 0.030 |" in block
    assert "| 9 | **-9.690** | 8.10 | 0 | -7.540 | 8.10 | 0 |" in block
    assert "| 10 | -9.690 | 9.00 | 1 | -7.540 | 9.00 | 1 |" in block
    # one thread only: 5,000 and 3,000 at batch 1, x10 at batch 100
    assert "| Cosserat solves per second, batch 1 | 5,000 | 3,000 |" in block
    assert "| Cosserat solves per second, batch 100 | 50,000 | 30,000 |" in block
    assert (reports / SECOND / "figures" / "nll_vs_k_robots.png").stat().st_size > 10_000


def test_a_missing_output_names_the_file_and_its_command(tmp_path):
    reports = tmp_path / "reports"
    _robot(reports, selected=9, base=-9.6)
    readme = tmp_path / "README.md"
    readme.write_text(f"{START}\n{END}\n")
    with pytest.raises(FileNotFoundError, match=r"rao_2seg/sweeps/n_components.json: `make rao`"):
        update_readme(readme, reports)
    assert readme.read_text() == f"{START}\n{END}\n"


def test_the_readme_has_the_block():
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    assert text.count(START) == 1 and text.count(END) == 1
