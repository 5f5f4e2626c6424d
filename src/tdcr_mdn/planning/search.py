"""The search settings of a plan: what the optimisers lower and how they are compared."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from tdcr_mdn.planning.objectives import OBJECTIVES
from tdcr_mdn.planning.optimize import METHODS


@dataclass
class SearchSettings:
    """What the optimisers lower and how they are compared (``planner.search``).

    Attributes:
        objective: ``"p_robot"`` (the robot's collision probability along the motion,
            the default) or ``"point_bound"`` (the paper's trajectory bound, paper mode).
        methods: the optimisers run on every task (``bo`` and the baselines ``random``,
            ``exhaustive``).
        seeds: optimiser seeds per task (each method from the same initial trajectory).
        risk_samples: realisations per ``P_robot`` evaluation of the objective (the same
            ones for every evaluation of a run: common random numbers).
        risk_clearance: m, the clearance of the ``P_robot`` objective.
        max_body_step: m, the dense states of the ``P_robot`` objective.
        exhaustive_candidates: candidates ``exhaustive`` evaluates per iteration, per
            objective (None: all).
        max_evaluations: every method's evaluation budget, per objective (None: the
            optimiser's ``n_iterations`` alone: for the point bound, which costs
            milliseconds, ``exhaustive`` then evaluates far more; ``P_robot`` costs about a
            second, so every method gets the same count).
        solvability_time_limit: s, the long-budget PRM run on a task the planner did not
            solve, to tell unsolvable tasks from failures (0: not run).
    """

    objective: str = "p_robot"
    methods: tuple[str, ...] = ("bo", "random", "exhaustive")
    seeds: int = 1
    risk_samples: int = 256
    risk_clearance: float = 0.0
    max_body_step: float = 1e-3
    exhaustive_candidates: dict[str, Any] = field(
        default_factory=lambda: {"point_bound": None, "p_robot": 4}
    )
    max_evaluations: dict[str, Any] = field(
        default_factory=lambda: {"point_bound": None, "p_robot": 20}
    )
    solvability_time_limit: float = 60.0

    def __post_init__(self) -> None:
        self.methods = tuple(str(m) for m in self.methods)
        if self.objective not in OBJECTIVES:
            raise ValueError(f"planner.search.objective={self.objective!r}: allowed {OBJECTIVES}")
        unknown = sorted(set(self.methods) - set(METHODS))
        if unknown or "bo" not in self.methods:
            raise ValueError(
                f"planner.search.methods={list(self.methods)}: unknown {unknown}; allowed "
                f"{METHODS}, and 'bo' (the baselines are compared with it) must be one"
            )
        for name, ok, allowed in (
            ("seeds", int(self.seeds) >= 1, ">= 1"),
            ("risk_samples", int(self.risk_samples) >= 1, ">= 1"),
            ("risk_clearance", self.risk_clearance >= 0, ">= 0 m"),
            ("max_body_step", self.max_body_step > 0, "> 0 m"),
            ("solvability_time_limit", self.solvability_time_limit >= 0, ">= 0 s (0: off)"),
        ):
            if not ok:
                raise ValueError(
                    f"planner.search.{name}={getattr(self, name)!r}: must be {allowed}"
                )
        self.exhaustive_candidates = _per_objective(
            "exhaustive_candidates", self.exhaustive_candidates, "every candidate"
        )
        self.max_evaluations = _per_objective("max_evaluations", self.max_evaluations, "no limit")


def _per_objective(name: str, values: Any, none: str) -> dict[str, int | None]:
    """A ``{objective: count or None}`` block, checked."""
    out = dict(values)
    for key, value in out.items():
        if key not in OBJECTIVES or not (value is None or int(value) >= 1):
            raise ValueError(
                f"planner.search.{name}.{key}={value!r}: keys are {OBJECTIVES}, values "
                f"null ({none}) or >= 1"
            )
    return {k: None if v is None else int(v) for k, v in out.items()}
