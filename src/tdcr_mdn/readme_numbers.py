"""The README's "What `make run` gives" numbers, written from the stages' headline metrics.

``make readme-numbers`` (after ``make run``) rewrites the block between
``<!-- numbers:start -->`` and ``<!-- numbers:end -->`` of README.md from
``reports/metrics/*.json`` (:mod:`tdcr_mdn.headline`), so the README quotes what the
pipeline produced, not a number from another run:

    python -m tdcr_mdn.readme_numbers README.md reports
    python -m tdcr_mdn.readme_numbers --stage-times reports   # the wall time of every stage

Placeholders of :data:`TEMPLATE` name a headline file (:data:`SOURCES`) and a key,
``{plan.tasks_solved}``, with a format (``{eval.nll:.2f}``) or a conversion: ``!M``
millions (``4.4 M``), ``!n`` a count (``1,280``).
"""

from __future__ import annotations

import json
import os
import re
import string
import sys
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from tdcr_mdn.headline import WALL_KEY
from tdcr_mdn.io import atomic_write_text

START, END = "<!-- numbers:start -->", "<!-- numbers:end -->"

# headline files (under the reports folder) by the name the template gives them
SOURCES = {
    "demo": "metrics/robot_demo.json",
    "data": "metrics/simulate_default.json",
    "sweep": "sweeps/metrics/n_components.json",
    "eval": "metrics/eval.json",
    "risk_model": "metrics/risk_model.json",
    "risk": "metrics/risk.json",
    "plan": "metrics/plan.json",
}
# dvc.yaml's stages by the headline that records their wall time (tdcr_mdn.headline.WALL_KEY)
STAGES = {
    "demo": "demo",
    "simulate": "data",
    "train": "sweep",
    "evaluate": "eval",
    "train_risk": "risk_model",
    "plan": "plan",
    "risk": "risk",
}

TEMPLATE = """\
- **Data** (`reports/metrics/simulate_default.json`): {data.configs!n} configurations
  ({data.train_configs!n} train, {data.test_configs!n} test), {data.trials!n} captures,
  {data.points!M} points.
- **Sweep** (`reports/sweeps/metrics/n_components.json`): {sweep.jobs!n} jobs
  (K = 1..{sweep.max_k!n}), {sweep.collapsed_jobs!n} with mode collapse;
  the selected K is {sweep.selected_k!n} (validation NLL {sweep.selected_val_nll:.2f},
  test NLL {sweep.selected_test_nll:.2f} nats per point, metres).
- **Evaluation** of the selected model (`reports/metrics/eval.json`, test split): NLL
  {eval.nll:.2f} nats per point, calibration error {eval.calibration_error:.3f}, oracle gap
  {eval.oracle_gap_cross_fitted:.3f} nats per point (cross-fitted), tip error
  {eval.tip_error_mm:.2f} mm; the noise-free Cosserat model with a fitted Gaussian tube
  {eval.cosserat_nll:.2f}, the constant-curvature model {eval.constant_curvature_nll:.2f}.
- **Against the model-quality targets** (README, "Model quality"): oracle gap
  {eval.oracle_gap_cross_fitted:.3f} (target <= 0.03); calibration error
  {eval.calibration_error:.3f} (<= 0.02; the EM oracle's own, cross-fitted,
  {eval.oracle_calibration_error:.3f}); {quality.lead:.2f} nats per point ahead of the
  Cosserat + tube baseline (>= 0.3); the worst tenth of the configurations
  {eval.nll_worst_decile_above_median:.2f} nats above the median (<= 1); tip error
  {quality.tip_ratio:.2f} x and backbone error {quality.backbone_ratio:.2f} x the Cosserat
  model's ({eval.cosserat_tip_error_mm:.2f} and {eval.cosserat_backbone_error_mm:.2f} mm;
  <= 1.1 x); {sweep.jobs_stopped_by_cap!n} of {sweep.jobs!n} sweep jobs ended by the epoch cap
  instead of early stopping.
- **Risk model** (`reports/metrics/risk.json`, reduced set of {risk.motions!n} motions):
  `P_robot` ECE {risk.robot_risk_ece:.3f}, Brier {risk.robot_risk_brier:.3f}, Spearman
  {risk.robot_risk_spearman:.2f}; the observed rate above the 95 % interval in
  {risk.robot_risk_above_upper_fraction:.1%} of the motions and below it in
  {risk.robot_risk_below_lower_fraction:.1%} (mean width {risk.robot_risk_mean_interval_width:.3f});
  the point bound ECE {risk.point_bound_ece:.3f}, the noise-free body with a margin
  {risk.cosserat_margin_ece:.3f}.
- **Planning** (`reports/metrics/plan.json`, cavity, {plan.tasks!n} tasks):
  {plan.tasks_solved!n} solved of {plan.tasks_solvable!n} solvable
  ({plan.planning_timeouts!n} stopped by the PRM's time cap); mean point bound
  {plan.initial_point_bound:.2g} -> {plan.bo_point_bound:.2g} and `P_robot`
  {plan.initial_p_robot:.2g} -> {plan.bo_p_robot:.2g} from the initial to the BO
  trajectory; the simulated robot collided in {plan.initial_rollout_collision_rate:.1%} of
  {plan.initial_rollouts!n} rollouts along the initial and
  {plan.bo_rollout_collision_rate:.1%} of {plan.bo_rollouts!n} along the BO trajectories.
- **Wall time per stage** (`stage_wall_s` of each headline: the stage's command from its
  process start, on the machine that ran it): simulate {stages.simulate:.0f} s, train
  {stages.train:.0f} s, evaluate {stages.evaluate:.0f} s, train_risk {stages.train_risk:.0f} s,
  plan {stages.plan:.0f} s, risk {stages.risk:.0f} s, demo {stages.demo:.0f} s;
  {stages.total:.0f} s ({stages.total_min:.1f} min) in all."""


class _Formatter(string.Formatter):
    def convert_field(self, value: Any, conversion: str | None) -> Any:
        if conversion == "M":
            return f"{value / 1e6:.1f} M"
        if conversion == "n":
            return f"{int(value):,}"
        return super().convert_field(value, conversion)


def read_headlines(reports: str | os.PathLike[str]) -> dict[str, dict[str, float]]:
    """The headline files of :data:`SOURCES` under ``reports``; a missing one says which
    command writes it."""
    out = {}
    for name, relative in SOURCES.items():
        path = Path(reports) / relative
        if not path.is_file():
            raise FileNotFoundError(f"no headline metrics file {path}: run `make run` first")
        out[name] = json.loads(path.read_text(encoding="utf-8"))
    out["stages"] = stage_times(out)
    out["quality"] = quality(out["eval"])
    return out


def quality(evaluation: Mapping[str, float]) -> dict[str, float]:
    """The model-quality comparisons that are not one headline number: the MDN's NLL lead
    over the Cosserat + tube baseline (nats per point, positive = the MDN is better) and its
    tip and backbone errors as multiples of the Cosserat model's."""
    try:
        return {
            "lead": evaluation["cosserat_nll"] - evaluation["nll"],
            "tip_ratio": evaluation["tip_error_mm"] / evaluation["cosserat_tip_error_mm"],
            "backbone_ratio": evaluation["backbone_error_mm"]
            / evaluation["cosserat_backbone_error_mm"],
        }
    except KeyError as err:
        raise KeyError(
            f"{SOURCES['eval']} lacks {err}: rerun the evaluate stage (dvc repro -s evaluate)"
        ) from None


def stage_times(headlines: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """Each stage's wall time (s) from its headline, plus ``total`` (s) and ``total_min``;
    a headline without it (written before the key existed) says to rerun the stage."""
    times = {}
    for stage, source in STAGES.items():
        if WALL_KEY not in headlines[source]:
            raise KeyError(
                f"{SOURCES[source]} has no {WALL_KEY!r}: it was written by an older version; "
                f"rerun the {stage} stage (dvc repro --force -s {stage})"
            )
        times[stage] = float(headlines[source][WALL_KEY])
    total = sum(times.values())
    return {**times, "total": total, "total_min": total / 60.0}


def stage_table(reports: str | os.PathLike[str]) -> str:
    """The wall time of every stage of the last run that wrote ``reports``, as a table."""
    times = read_headlines(reports)["stages"]
    rows = [f"{stage:<12}{times[stage]:>9.1f}" for stage in STAGES]
    rule = "-" * 21
    total = f"{'total':<12}{times['total']:>9.1f}  ({times['total_min']:.1f} min)"
    return "\n".join([f"{'stage':<12}{'wall [s]':>9}", rule, *rows, rule, total])


def render(headlines: Mapping[str, Mapping[str, float]], template: str = TEMPLATE) -> str:
    """``template`` with its format fields filled from ``headlines``."""
    spaces = {name: SimpleNamespace(**values) for name, values in headlines.items()}
    try:
        return _Formatter().format(template, **spaces)
    except (AttributeError, KeyError) as err:
        raise KeyError(
            f"the README template names {err}, which the headline metrics "
            f"({', '.join(sorted(headlines))}) lack: a stage's headline keys changed"
        ) from err


def fill_block(text: str, block: str, start: str = START, end: str = END) -> str:
    """``text`` with the part between ``start`` and ``end`` (:data:`START` and :data:`END`)
    replaced by ``block``."""
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.DOTALL)
    if len(pattern.findall(text)) != 1:
        raise ValueError(f"the README needs exactly one {start} ... {end} block")
    return pattern.sub(lambda _: f"{start}\n{block}\n{end}", text)


def template_pattern(template: str = TEMPLATE) -> re.Pattern[str]:
    """A regular expression that the rendered template matches for any numbers (each
    format field some characters of one line)."""
    parts = re.split(r"\{[^{}]+\}", template)
    return re.compile(r"[^\n{}]+?".join(re.escape(p) for p in parts))


def update_readme(readme: str | os.PathLike[str], reports: str | os.PathLike[str]) -> str:
    """Rewrite the numbers block of ``readme`` from the headlines under ``reports``."""
    block = render(read_headlines(reports))
    atomic_write_text(readme, fill_block(Path(readme).read_text(encoding="utf-8"), block))
    return block


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(
            "usage: python -m tdcr_mdn.readme_numbers README.md REPORTS_DIR\n"
            "       python -m tdcr_mdn.readme_numbers --stage-times REPORTS_DIR"
        )
    if sys.argv[1] == "--stage-times":
        print(stage_table(sys.argv[2]))
    else:
        print(update_readme(sys.argv[1], sys.argv[2]))
