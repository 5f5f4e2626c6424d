"""``tdcr-bench plan``: time of the point bound per configuration (the paper's bound on the
probability that a point drawn from the predicted mixture lies outside free space).

The mixtures are synthetic but shaped like the MDN's: ``K`` components spread along a
constant-curvature body of the 0.2 m robot (random bending plane and curvature), each
elongated along the body (``sigma_along``) and thin across it (``sigma_across``).
Times are CPU seconds of this process (``time.process_time``; numpy runs the bound on
one core) and wall seconds, best of ``repeats``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from tdcr_mdn.bench.measure import best_of
from tdcr_mdn.bench.tasks import environment_or_skip, run_task_benchmark
from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning.bound import component_bounds, point_bound
from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.robot.constant_curvature import bending_arcs

CASES = ("point_bound", "robot_risk", "task")


def synthetic_mixtures(
    n_configs: int,
    n_components: int,
    *,
    seed: int = 0,
    length: float = 0.2,
    max_curvature: float = 12.0,
    sigma_along: float = 0.012,
    sigma_across: float = 0.002,
) -> GaussianMixture:
    """Mixtures over constant-curvature robot bodies in the base frame.

    Args:
        n_configs: batch size ``B``.
        n_components: ``K`` components, centred at arc lengths ``(k + 1/2) L / K``.
        seed: random seed.
        length: body length ``L``, m.
        max_curvature: curvatures are uniform in ``[0, max_curvature]`` 1/m.
        sigma_along, sigma_across: standard deviations along and across the body, m.

    Returns:
        float64 :class:`GaussianMixture` of batch ``B`` (weights from a Dirichlet).
    """
    rng = np.random.default_rng(seed)
    s = (np.arange(n_components) + 0.5) / n_components * length
    kappa = rng.uniform(0.0, max_curvature, n_configs)
    phi = rng.uniform(0.0, 2 * np.pi, n_configs)
    means, tangent = bending_arcs(kappa * length, phi, s, length)  # [B, K, 3] m, [B, K, 3]
    outer = tangent[..., :, None] * tangent[..., None, :]
    cov = sigma_across**2 * np.eye(3) + (sigma_along**2 - sigma_across**2) * outer
    # Precision = L L^T (Cholesky, L lower) = U^T U with U = L^T upper triangular.
    factors = np.swapaxes(np.linalg.cholesky(np.linalg.inv(cov)), -1, -2)
    weights = rng.dirichlet(np.full(n_components, 5.0), n_configs)
    return GaussianMixture(
        weights=torch.from_numpy(weights),
        means=torch.from_numpy(means),
        precision_factors=torch.from_numpy(np.ascontiguousarray(factors)),
    )


def time_point_bound(
    gmm: GaussianMixture, env: Environment, *, repeats: int = 3, prefilter: bool = True
) -> dict[str, float]:
    """Best-of-``repeats`` CPU and wall time of :func:`point_bound`, per configuration."""
    point_bound(gmm[:2], env, prefilter=prefilter)  # build the cached triangle index
    wall, cpu, bound = best_of(lambda: point_bound(gmm, env, prefilter=prefilter), repeats)
    n = gmm.batch_size
    return {
        "ms_per_config_cpu": 1e3 * cpu / n,
        "ms_per_config_wall": 1e3 * wall / n,
        "mean_point_bound": float(np.mean(bound)),
    }


def run_benchmark(
    envs: Mapping[str, Mapping[str, Any]],
    *,
    n_configs: int = 256,
    n_components: Sequence[int] = (1, 5, 10),
    repeats: int = 3,
    seed: int = 0,
    sigma_along: float = 0.012,
    sigma_across: float = 0.002,
    cases: Sequence[str] = ("point_bound",),
    tasks: Mapping[str, Any] | None = None,
    client: Any = None,
) -> list[dict[str, Any]]:
    """Records per environment and K: point-bound time per configuration and half-space
    counts (case ``point_bound``); with ``robot_risk`` or ``task`` in ``cases``, those of
    :func:`tdcr_mdn.bench.tasks.run_task_benchmark` with the keywords of ``tasks``.

    Args:
        envs: environment configs by name (``conf/env/``, with ``_target_``); built here one
            by one, so an absent mesh file is reported as ``skipped``.
        n_configs: configurations ``B`` per mixture batch.
        n_components: the ``K`` values timed.
        repeats: timed runs per environment and K (the fastest counts).
        seed: seed of the synthetic mixtures.
        sigma_along, sigma_across: component spread along and across the body, m.
        cases: a subset of :data:`CASES`.
        tasks: the keywords of the task cases (robot, planner, models, counts).
        client: the MLflow client (a registry model URI).
    """
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        raise ValueError(f"bench.run.cases: unknown {unknown}; allowed: {list(CASES)}")
    records = []
    if "point_bound" in cases:
        spread = (float(sigma_along), float(sigma_across))
        records += _point_bound_records(envs, n_configs, n_components, repeats, seed, *spread)
    task_cases = [c for c in cases if c != "point_bound"]
    if task_cases:
        records += run_task_benchmark(envs, cases=task_cases, client=client, **dict(tasks or {}))
    return records


def _point_bound_records(
    envs: Mapping[str, Mapping[str, Any]],
    n_configs: int,
    n_components: Sequence[int],
    repeats: int,
    seed: int,
    sigma_along: float,
    sigma_across: float,
) -> list[dict[str, Any]]:
    """The ``point_bound`` case's records (see :func:`run_benchmark`)."""
    records: list[dict[str, Any]] = []
    for env_name, env_cfg in envs.items():
        env = environment_or_skip(str(env_name), env_cfg)
        if isinstance(env, dict):
            records.append(env)
            continue
        for k in n_components:
            gmm = synthetic_mixtures(
                int(n_configs),
                int(k),
                seed=int(seed),
                sigma_along=float(sigma_along),
                sigma_across=float(sigma_across),
            )
            timing = time_point_bound(gmm, env, repeats=int(repeats))
            _, counts = component_bounds(gmm, env)
            records.append(
                {
                    "case": "point_bound",
                    "env": str(env_name),
                    "triangles": env.n_triangles,
                    "K": int(k),
                    "configs": gmm.batch_size,
                    **timing,
                    "mean_halfspaces_per_component": float(counts.mean()),
                }
            )
    return records
