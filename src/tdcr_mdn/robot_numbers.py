"""The README's two-robot block: the K sweep on the reference robot and on rao_2seg.

The seed paper expects the right number of mixture components to be "robot specific".
``make rao-numbers`` (run by ``make rao`` after ``dvc repro studies/rao_2seg/dvc.yaml``)
answers that for a second robot. It rewrites the block between ``<!-- robots:start -->``
and ``<!-- robots:end -->`` of README.md from both robots' outputs: the reference robot's
from ``make run`` under ``reports/``, the second robot's from ``make rao`` under
``reports/<robot>/``. It also draws both NLL curves in one figure,
``reports/<robot>/figures/nll_vs_k_robots.png``:

    python -m tdcr_mdn.robot_numbers README.md reports

A missing output raises FileNotFoundError naming the file and the command that writes it.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tdcr_mdn.io import atomic_savefig, atomic_write_text
from tdcr_mdn.paper_numbers import first_collapse
from tdcr_mdn.paper_numbers import format_number as _f
from tdcr_mdn.readme_numbers import fill_block

START, END = "<!-- robots:start -->", "<!-- robots:end -->"
SECOND = "rao_2seg"  # the second robot: its outputs live under reports/<SECOND>/
# the files each robot's table reads (under its reports folder) and what writes them
SOURCES = {
    "sweep": "sweeps/n_components.json",
    "sweep_headline": "sweeps/metrics/n_components.json",
    "eval": "metrics/eval.json",
    "data": "metrics/simulate_default.json",
}
# the Cosserat benchmark of each robot, one run of studies/rao_2seg (bench_rao and
# bench_rao_reference), under reports/<SECOND>/
BENCH = {SECOND: "bench/robot.json", "reference": "bench/robot_tdcr_4tendon.json"}


def _read(path: Path, writer: str) -> Any:
    if not path.is_file():
        raise FileNotFoundError(f"no {path}: {writer} writes it; run it first")
    return json.loads(path.read_text(encoding="utf-8"))


def read_outputs(reports: str | os.PathLike[str]) -> dict[str, Any]:
    """``{"reference": {...}, SECOND: {...}}``: each robot's records of :data:`SOURCES`
    (the second robot's also its benchmark)."""
    out: dict[str, Any] = {}
    for robot, folder, writer in (
        ("reference", Path(reports), "`make run`"),
        (SECOND, Path(reports) / SECOND, "`make rao`"),
    ):
        out[robot] = {name: _read(folder / rel, writer) for name, rel in SOURCES.items()}
    for robot, rel in BENCH.items():
        out[robot]["bench"] = _read(Path(reports) / SECOND / rel, "`make rao` (its benchmarks)")
    return out


def robot_cells(r: Mapping[str, Any]) -> dict[str, str]:
    """One robot's column of the summary table: ``{quantity: formatted value}``."""
    sweep, ev, data = r["sweep"], r["eval"], r["data"]
    jobs = sweep["jobs"]
    sel = jobs[sweep["selection"]["job"]]
    first = first_collapse(jobs)
    models = ("nll", "cosserat_nll", "constant_curvature_nll")
    return {
        "training / test configurations": (f"{data['train_configs']:,} / {data['test_configs']:,}"),
        "points per capture (mean)": _f(data["points_per_capture"], ",.0f"),
        "selected K": str(sweep["selection"]["n_components"]),
        "validation / test NLL of the selected K (nats per point, m)": (
            f"{_f(sel['val_nll'], '.3f')} / {_f(sel['test_nll'], '.3f')}"
        ),
        "effective K of the selected model (validation)": _f(sel["val_mode"]["effective_k"], ".2f"),
        "first K with a collapsed component": (
            f"K = {first}" if first else f"none up to K = {len(jobs)}"
        ),
        "jobs ended by the epoch cap": str(r["sweep_headline"]["jobs_stopped_by_cap"]),
        "NLL gain from K = 1 to the selected K (validation)": _f(
            jobs["k01"]["val_nll"] - sel["val_nll"], ".3f"
        ),
        "test NLL: MDN / Cosserat + tube / constant curvature + tube": " / ".join(
            _f(ev.get(k), ".2f") for k in models
        ),
        "calibration error / cross-fitted oracle gap": (
            f"{_f(ev['calibration_error'], '.3f')} / {_f(ev['oracle_gap_cross_fitted'], '.2f')}"
        ),
        "tip error: MDN / noise-free Cosserat (mm)": (
            f"{_f(ev['tip_error_mm'], '.1f')} / {_f(ev['cosserat_tip_error_mm'], '.1f')}"
        ),
    }


def summary_rows(out: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """``(quantity, reference robot, second robot)`` rows."""
    ref, second = robot_cells(out["reference"]), robot_cells(out[SECOND])
    return [(name, ref[name], second[name]) for name in ref]


def k_table(out: Mapping[str, Any]) -> str:
    """Validation NLL, effective K and dead components per K, both robots."""
    lines = [
        "| K | reference: val NLL | effective K | dead | rao_2seg: val NLL | effective K | dead |",
        "|---|---|---|---|---|---|---|",
    ]
    jobs = {robot: out[robot]["sweep"]["jobs"] for robot in ("reference", SECOND)}
    for name in sorted(set(jobs["reference"]) | set(jobs[SECOND])):
        cells = [str(int(name[1:]))]
        for robot in ("reference", SECOND):
            job = jobs[robot].get(name)
            if job is None:
                cells += ["–"] * 3
                continue
            mark = "**" if job.get("selected") else ""
            dead = round(job["val_mode"]["dead_fraction"] * job["n_components"])
            nll = f"{mark}{_f(job['val_nll'], '.3f')}{mark}"
            cells += [nll, _f(job["val_mode"]["effective_k"], ".2f"), str(dead)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def throughput(report: Mapping[str, Any]) -> dict[int, float]:
    """Shapes per second by batch size: displacement control, one thread."""
    return {
        int(r["batch"]): float(r["configs_per_s"])
        for r in report["records"]
        if r.get("case") == "displacement_gravity" and r.get("threads") == 1
    }


def bench_rows(out: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """Cosserat throughput rows, ``(batch, reference, second robot)``."""
    ref, second = (throughput(out[r]["bench"]) for r in ("reference", SECOND))
    return [
        (
            f"Cosserat solves per second, batch {b:,}",
            _f(ref.get(b), ",.0f"),
            _f(second.get(b), ",.0f"),
        )
        for b in sorted(set(ref) | set(second))
    ]


def figure(out: Mapping[str, Any], path: Path) -> Path:
    """Validation NLL gain over K = 1 per K for both robots (the selected K marked)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for robot, label in (("reference", "tdcr_4tendon (reference)"), (SECOND, SECOND)):
        jobs = sorted(out[robot]["sweep"]["jobs"].values(), key=lambda j: j["n_components"])
        base = jobs[0]["val_nll"]
        ks = [j["n_components"] for j in jobs]
        gain = [base - j["val_nll"] for j in jobs]
        (line,) = ax.plot(ks, gain, "o-", label=label)
        for k, g, j in zip(ks, gain, jobs, strict=True):
            if j.get("selected"):
                ax.plot(k, g, "*", ms=16, color=line.get_color())
    ax.set_xlabel("K (mixture components)")
    ax.set_ylabel("validation NLL gain over K = 1 (nats per point)")
    ax.set_title("How many components each robot needs (star: the selected K)")
    ax.set_xticks(range(1, 11))
    ax.grid(alpha=0.3)
    ax.legend()
    return atomic_savefig(fig, path, dpi=130)


def render(out: Mapping[str, Any]) -> str:
    lines = [
        "| | reference robot (`tdcr_4tendon`, `make run`) | `rao_2seg` (`make rao`) |",
        "|---|---|---|",
        *(f"| {q} | {a} | {b} |" for q, a, b in summary_rows(out) + bench_rows(out)),
        "",
        "Per K (validation split; bold: the selected K; dead: components below 1 % mean weight):",
        "",
        k_table(out),
        "",
        "The Cosserat rows: `tdcr-bench robot` of each robot in one run (displacement "
        "control, one thread; `reports/rao_2seg/bench/`).",
    ]
    return "\n".join(lines)


def update_readme(readme: str | os.PathLike[str], reports: str | os.PathLike[str]) -> str:
    """Rewrite the two-robot block of ``readme`` and draw the figure."""
    out = read_outputs(reports)
    figure(out, Path(reports) / SECOND / "figures" / "nll_vs_k_robots.png")
    block = render(out)
    text = Path(readme).read_text(encoding="utf-8")
    atomic_write_text(readme, fill_block(text, block, START, END))
    return block


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: python -m tdcr_mdn.robot_numbers README.md REPORTS_DIR")
    try:
        print(update_readme(*sys.argv[1:]))
    except FileNotFoundError as err:
        raise SystemExit(f"error: {err}") from None
