"""``tdcr-bench robot``: configurations per second of the rod solver.

Cases: ``tension_noload`` (tensions in, no gravity: the fast path), ``tension_gravity``
(tensions in, gravity as configured) and ``displacement_gravity`` (displacements in,
gravity as configured: what data collection runs). Inputs are drawn uniformly from a seed
within the robot's limits (tensions up to ``bench.max_tension``). Each case and batch size
is solved once to warm up and then ``bench.repeats`` times; the fastest run counts.
``bench.threads`` sets torch's intra-op threads for the run (null: leave as is).
"""

from __future__ import annotations

import time
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from tdcr_mdn.robot.robot import TendonRobot
from tdcr_mdn.threads import torch_threads

CASES = ("tension_noload", "tension_gravity", "displacement_gravity")


def _inputs(robot: TendonRobot, case: str, batch: int, max_tension: float, seed: int):
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(batch, robot.n_tendons, generator=g, dtype=torch.float64)
    if case.startswith("tension"):
        return u * max_tension
    lo, hi = robot.displacement_limits
    return lo + (hi - lo) * u


def run_benchmark(cfg: DictConfig) -> list[dict[str, Any]]:
    """One record per case and batch size: configs/s, s/config, converged fraction."""
    bench = cfg.bench
    cases = list(bench.get("cases", CASES))
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        raise ValueError(f"bench.cases: unknown {unknown}; allowed: {list(CASES)}")
    batches = [int(b) for b in bench.batch_sizes]
    if not batches or min(batches) < 1:
        raise ValueError(f"bench.batch_sizes={batches!r}: need positive batch sizes")
    repeats = int(bench.get("repeats", 3))
    if repeats < 1:
        raise ValueError(f"bench.repeats={repeats!r}: must be >= 1")
    seed = int(bench.get("seed", 0))
    robot_cfg = OmegaConf.to_container(cfg.robot, resolve=True)
    robot = TendonRobot.from_config(robot_cfg)
    weightless = TendonRobot.from_config({**robot_cfg, "gravity": None})
    max_tension = bench.get("max_tension")
    max_tension = robot.tension_limit if max_tension is None else float(max_tension)
    if not 0.0 < max_tension <= robot.tension_limit:
        raise ValueError(
            f"bench.max_tension={max_tension!r} N: must be in (0, {robot.tension_limit}] N"
        )
    with torch_threads(bench.get("threads"), "bench.threads"):
        return _run_cases(robot, weightless, cases, batches, repeats, seed, max_tension)


def _run_cases(
    robot: TendonRobot,
    weightless: TendonRobot,
    cases: list[str],
    batches: list[int],
    repeats: int,
    seed: int,
    max_tension: float,
) -> list[dict[str, Any]]:
    records = []
    for case in cases:
        solver = weightless if case == "tension_noload" else robot
        solve = (
            solver.solve_displacements if case.startswith("displacement") else solver.solve_tensions
        )
        solve(_inputs(solver, case, 8, max_tension, seed + 1))  # warm-up
        for batch in batches:
            x = _inputs(solver, case, batch, max_tension, seed)
            best_wall = best_cpu = float("inf")
            for _ in range(repeats):
                cpu, wall = time.process_time(), time.perf_counter()
                sol = solve(x)
                best_wall = min(best_wall, time.perf_counter() - wall)
                best_cpu = min(best_cpu, time.process_time() - cpu)
            records.append(
                {
                    "case": case,
                    "batch": batch,
                    "configs_per_s": batch / best_wall,
                    "seconds_per_config": best_wall / batch,
                    "cpu_seconds_per_config": best_cpu / batch,
                    "converged": float(sol.converged.double().mean()),
                    "within_limits": float(sol.within_limits.double().mean()),
                    "n_nodes": solver.n_nodes,
                    "threads": torch.get_num_threads(),
                }
            )
    return records
