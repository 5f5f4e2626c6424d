"""``tdcr-bench robot``: configurations per second of the rod solver.

Cases: ``tension_noload`` (tensions in, no gravity: the fast path), ``tension_gravity``
(tensions in, gravity as configured) and ``displacement_gravity`` (displacements in,
gravity as configured: what data collection runs). Inputs are drawn uniformly from a seed
within the robot's limits (tensions up to ``max_tension``). Each case and batch size is
solved once to warm up and then ``repeats`` times; the fastest run counts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from tdcr_mdn.bench.measure import best_of
from tdcr_mdn.config import to_plain
from tdcr_mdn.robot.robot import TendonRobot

CASES = ("tension_noload", "tension_gravity", "displacement_gravity")


def _inputs(
    robot: TendonRobot, case: str, batch: int, max_tension: float, seed: int
) -> torch.Tensor:
    """``[batch, T]`` tensions (N) or displacements (m), uniform within the limits."""
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(batch, robot.n_tendons, generator=g, dtype=torch.float64)
    if case.startswith("tension"):
        return u * max_tension
    lo, hi = robot.displacement_limits
    return lo + (hi - lo) * u


def run_benchmark(
    robot: Mapping[str, Any],
    *,
    batch_sizes: Sequence[int],
    cases: Sequence[str] = CASES,
    repeats: int = 3,
    seed: int = 0,
    max_tension: float | None = None,
    tension_fraction: float | None = None,
) -> list[dict[str, Any]]:
    """One record per case and batch size: configs/s, s/config, converged fraction.

    Args:
        robot: the robot config (``conf/robot/``).
        batch_sizes: configurations per solve.
        cases: a subset of :data:`CASES`.
        repeats: timed solves per case and batch (the fastest counts).
        seed: seed of the inputs.
        max_tension: upper end of the drawn tensions, N (None: ``tension_fraction`` of the
            robot's tension_limit).
        tension_fraction: with ``max_tension`` None, the drawn tensions' upper end as a
            share of the robot's tension_limit, in (0, 1] (None: 1).
    """
    cases = list(cases)
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        raise ValueError(f"bench.run.cases: unknown {unknown}; allowed: {list(CASES)}")
    batches = [int(b) for b in batch_sizes]
    if not batches or min(batches) < 1:
        raise ValueError(f"bench.run.batch_sizes={batches!r}: need positive batch sizes")
    if int(repeats) < 1:
        raise ValueError(f"bench.run.repeats={repeats!r}: must be >= 1")
    robot_cfg = to_plain(robot)
    solver = TendonRobot.from_config(robot_cfg)
    weightless = TendonRobot.from_config({**robot_cfg, "gravity": None})
    if max_tension is None:
        fraction = 1.0 if tension_fraction is None else float(tension_fraction)
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"bench.run.tension_fraction={tension_fraction!r}: must be in (0, 1]")
        max_tension = fraction * solver.tension_limit
    max_tension = float(max_tension)
    if not 0.0 < max_tension <= solver.tension_limit:
        raise ValueError(
            f"bench.run.max_tension={max_tension!r} N: must be in (0, {solver.tension_limit}] N"
        )
    return [
        record
        for case in cases
        for record in _time_case(
            weightless if case == "tension_noload" else solver,
            case,
            batches,
            int(repeats),
            int(seed),
            max_tension,
        )
    ]


def _time_case(
    solver: TendonRobot,
    case: str,
    batches: list[int],
    repeats: int,
    seed: int,
    max_tension: float,
) -> list[dict[str, Any]]:
    """The records of one case, one per batch size (after one warm-up solve)."""
    solve = solver.solve_displacements if case.startswith("displacement") else solver.solve_tensions
    solve(_inputs(solver, case, 8, max_tension, seed + 1))  # warm-up
    records = []
    for batch in batches:
        x = _inputs(solver, case, batch, max_tension, seed)
        wall, cpu, sol = best_of(lambda x=x: solve(x), repeats)
        records.append(
            {
                "case": case,
                "batch": batch,
                "configs_per_s": batch / wall,
                "seconds_per_config": wall / batch,
                "cpu_seconds_per_config": cpu / batch,
                "converged": float(sol.converged.double().mean()),
                "within_limits": float(sol.within_limits.double().mean()),
                "n_nodes": solver.n_nodes,
                "threads": torch.get_num_threads(),
            }
        )
    return records
