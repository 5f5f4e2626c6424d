"""The README's paper-study table, written from the outputs of ``make paper``.

``make paper-numbers`` (run by ``make paper`` after ``dvc repro studies/paper/dvc.yaml``)
rewrites the block between ``<!-- paper:start -->`` and ``<!-- paper:end -->`` of
README.md: the seed paper's reported figures beside this project's on ``data=paper``, the
collapse ablation's table, and what differs, so the README quotes the study's own files:

    python -m tdcr_mdn.paper_numbers README.md reports models

A missing output raises FileNotFoundError naming the file and the stage that writes it.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tdcr_mdn.io import atomic_write_text
from tdcr_mdn.readme_numbers import fill_block

START, END = "<!-- paper:start -->", "<!-- paper:end -->"
SWEEP, ABLATION, EVAL = "paper", "paper_ablation", "paper_eval"

# the study's files (under the reports folder) and the stage of studies/paper/dvc.yaml that
# writes each
SOURCES = {
    "sweep": (f"sweeps/{SWEEP}.json", "train_paper"),
    "eval": (f"metrics/{EVAL}.json", "evaluate_paper"),
    "eval_record": (f"{EVAL}.json", "evaluate_paper"),
    "bench": ("bench/mdn_paper.json", "bench_paper"),
    "ablation": (f"ablation/{ABLATION}.json", "ablation_paper"),
}
# the seed paper's reported figures (the project's design notes); the rest it does not report
PAPER = {"selected_k": 5, "collapse": "above K = 5", "mdn_ms": 0.33, "cosserat_ms": 0.39}
NOT_REPORTED = "not reported"


def _missing(path: Path, stage: str) -> FileNotFoundError:
    return FileNotFoundError(
        f"no {path}: the paper study's stage {stage} writes it; run `make paper` "
        f"(or `dvc repro studies/paper/dvc.yaml:{stage}`) first"
    )


def read_outputs(reports: str | os.PathLike[str], models: str | os.PathLike[str]) -> dict[str, Any]:
    """The study's records (:data:`SOURCES`) and each K-sweep job's ``result.json`` under
    ``<models>/paper/<job>/`` (``train_results``)."""
    out: dict[str, Any] = {}
    for name, (relative, stage) in SOURCES.items():
        path = Path(reports) / relative
        if not path.is_file():
            raise _missing(path, stage)
        out[name] = json.loads(path.read_text(encoding="utf-8"))
    out["train_results"] = {}
    for job in out["sweep"]["jobs"]:
        path = Path(models) / SWEEP / job / "result.json"
        if not path.is_file():
            raise _missing(path, "train_paper")
        out["train_results"][job] = json.loads(path.read_text(encoding="utf-8"))
    return out


def format_number(value: Any, spec: str) -> str:
    """``value`` in ``spec``; a missing or non-finite value as an en dash."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def first_collapse(jobs: Mapping[str, Mapping[str, Any]]) -> int | None:
    """The smallest K of the sweep with a collapsed model (None: none collapsed)."""
    ks = [int(j["n_components"]) for j in jobs.values() if j["collapsed"]]
    return min(ks) if ks else None


def bench_summary(report: Mapping[str, Any]) -> Mapping[str, Any]:
    """The ``case=summary`` record of ``tdcr-bench mdn`` (on one thread where there are
    several)."""
    rows = [r for r in report["records"] if r.get("case") == "summary"]
    if not rows:
        raise ValueError("the benchmark report holds no case=summary record")
    return min(rows, key=lambda r: (r.get("threads") != 1, r.get("threads") or 0))


def comparison_rows(out: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """``(quantity, paper, this project)`` rows of the comparison table."""
    sweep, ev, record = out["sweep"], out["eval"], out["eval_record"]
    jobs = sweep["jobs"]
    max_k = max(int(j["n_components"]) for j in jobs.values())
    collapse = first_collapse(jobs)
    bench = bench_summary(out["bench"])
    baselines = record.get("baselines", {})
    selected = sweep["selection"]["job"]
    seconds = [float(r.get("train_seconds") or 0.0) for r in out["train_results"].values()]
    mine_train = out["train_results"][selected].get("train_seconds")
    tip = (ev.get("tip_error_mm"), baselines.get("cosserat", {}).get("tip_error_mm"))
    n = NOT_REPORTED
    return [
        (
            "selected K (lowest validation NLL without collapse)",
            "5",
            str(sweep["selection"]["n_components"]),
        ),
        (
            "K at which components first collapse",
            PAPER["collapse"],
            f"K = {collapse}" if collapse else f"none up to K = {max_k}",
        ),
        (
            "test NLL of the selected model (nats per point, m)",
            n,
            format_number(ev.get("nll"), ".2f"),
        ),
        (
            "calibration error (mean abs. HDR coverage − level)",
            n,
            format_number(ev.get("calibration_error"), ".3f"),
        ),
        (
            "oracle gap, cross-fitted (nats per point)",
            n,
            format_number(ev.get("oracle_gap_cross_fitted"), ".2f"),
        ),
        ("NLL, noise-free Cosserat + fitted tube", n, format_number(ev.get("cosserat_nll"), ".2f")),
        (
            "NLL, constant curvature + fitted tube",
            n,
            format_number(ev.get("constant_curvature_nll"), ".2f"),
        ),
        (
            "tip error, MDN / noise-free Cosserat (mm)",
            n,
            f"{format_number(tip[0], '.1f')} / {format_number(tip[1], '.1f')}",
        ),
        ("backbone error of the MDN (mm)", n, format_number(ev.get("backbone_error_mm"), ".1f")),
        (
            "time per configuration, batch 1: MDN / Cosserat solve (ms)",
            f"{PAPER['mdn_ms']} / {PAPER['cosserat_ms']}",
            f"{format_number(bench['predict_single_us'] / 1e3, '.3f')} / "
            f"{format_number(bench['cosserat_single_us'] / 1e3, '.3f')}",
        ),
        (
            "training time: the K sweep's jobs summed / the selected job (min)",
            n,
            f"{format_number(sum(seconds) / 60, '.1f')} / "
            f"{format_number((mine_train or math.nan) / 60, '.1f')}",
        ),
    ]


def ablation_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The collapse ablation's rows as a markdown table."""
    lines = [
        "| variant | K | validation NLL | effective K | dead components | min weight | epochs |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['n_components']} | {format_number(r['val_nll'], '.2f')} | "
            f"{format_number(r['effective_k'], '.2f')} | "
            f"{format_number(r['dead_components'], 'd')} | "
            f"{format_number(r['min_weight'], '.3f')} | {format_number(r['epochs'], 'd')} |"
        )
    return "\n".join(lines)


def findings(out: Mapping[str, Any]) -> list[str]:
    """What agrees with the paper and what differs, as sentences read off the outputs."""
    sweep, rows = out["sweep"], out["ablation"]["rows"]
    k = int(sweep["selection"]["n_components"])
    collapse = first_collapse(sweep["jobs"])
    bench = bench_summary(out["bench"])
    ratio = bench["cosserat_single_us"] / bench["predict_single_us"]
    collapsing = sorted({r["variant"] for r in rows if r["collapsed"]})
    return [
        f"Selected K: {k}, the paper's {PAPER['selected_k']} "
        f"({'the same' if k == PAPER['selected_k'] else 'different'}).",
        "Collapse: "
        + (
            f"first at K = {collapse} (the paper: above K = 5)."
            if collapse
            else "no component of any K collapses (the paper: above K = 5)."
        ),
        f"Batch-1 time per configuration: the Cosserat solve takes {ratio:.1f}x the MDN's "
        f"(the paper: {PAPER['cosserat_ms'] / PAPER['mdn_ms']:.1f}x).",
        "Ablation: components collapse under "
        + (", ".join(f"`{v}`" for v in collapsing) if collapsing else "no variant")
        + f" (a component's mean validation weight < {out['ablation']['dead_weight']}).",
    ]


def render(out: Mapping[str, Any]) -> str:
    """The block: the comparison table, the findings and the ablation table."""
    lines = [
        "| | paper (reported) | this project (`data=paper`) |",
        "|---|---|---|",
        *(f"| {q} | {p} | {m} |" for q, p, m in comparison_rows(out)),
        "",
        *(f"- {s}" for s in findings(out)),
        "",
        f"Collapse ablation (`reports/ablation/{ABLATION}.csv`; mode statistics of the best "
        "epoch on the validation split):",
        "",
        ablation_table(out["ablation"]["rows"]),
    ]
    return "\n".join(lines)


def update_readme(
    readme: str | os.PathLike[str], reports: str | os.PathLike[str], models: str | os.PathLike[str]
) -> str:
    """Rewrite the paper block of ``readme`` from the study's outputs."""
    block = render(read_outputs(reports, models))
    text = Path(readme).read_text(encoding="utf-8")
    atomic_write_text(readme, fill_block(text, block, START, END))
    return block


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit("usage: python -m tdcr_mdn.paper_numbers README.md REPORTS_DIR MODELS_DIR")
    try:
        print(update_readme(*sys.argv[1:]))
    except FileNotFoundError as err:
        raise SystemExit(f"error: {err}") from None
