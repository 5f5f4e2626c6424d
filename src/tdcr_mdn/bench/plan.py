"""``tdcr-bench plan``: time of the collision bound per configuration.

The mixtures are synthetic but shaped like the MDN's: ``K`` components spread along a
constant-curvature body of the 0.2 m robot (random bending plane and curvature), each
elongated along the body (``sigma_along``) and thin across it (``sigma_across``).
Times are CPU seconds of this process (``time.process_time``; numpy runs the bound on
one core) and wall seconds, best of ``repeats``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig

from tdcr_mdn.models import GaussianMixture
from tdcr_mdn.planning.bound import collision_bound, component_bounds
from tdcr_mdn.planning.environment import Environment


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
    kappa = rng.uniform(0.0, max_curvature, n_configs)[:, None]
    phi = rng.uniform(0.0, 2 * np.pi, n_configs)[:, None]
    theta = kappa * s[None]
    safe = np.where(kappa > 1e-9, kappa, 1.0)
    radial = np.where(kappa > 1e-9, (1 - np.cos(theta)) / safe, 0.0)
    axial = np.where(kappa > 1e-9, np.sin(theta) / safe, s[None])
    means = np.stack([radial * np.cos(phi), radial * np.sin(phi), axial], axis=-1)
    tangent = np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1
    )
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


def time_collision_bound(
    gmm: GaussianMixture, env: Environment, *, repeats: int = 3, prefilter: bool = True
) -> dict[str, float]:
    """Best-of-``repeats`` CPU and wall time of :func:`collision_bound`, per configuration."""
    collision_bound(gmm[:2], env, prefilter=prefilter)  # build the cached triangle index
    cpu, wall = [], []
    for _ in range(max(int(repeats), 1)):
        c0, w0 = time.process_time(), time.perf_counter()
        bound = collision_bound(gmm, env, prefilter=prefilter)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    n = gmm.batch_size
    return {
        "ms_per_config_cpu": 1e3 * min(cpu) / n,
        "ms_per_config_wall": 1e3 * min(wall) / n,
        "mean_bound": float(np.mean(bound)),
    }


def run_benchmark(cfg: DictConfig) -> list[dict[str, Any]]:
    """Records per environment and K: bound time per configuration and half-space counts.

    Knobs (``cfg.bench``): ``envs`` (mapping name -> env config), ``n_configs``,
    ``n_components`` (list), ``repeats``, ``seed``, ``sigma_along``, ``sigma_across``.
    """
    bench = cfg.bench
    records: list[dict[str, Any]] = []
    for env_name, env_cfg in bench.envs.items():
        try:
            env = instantiate(env_cfg, _convert_="all")
        except (FileNotFoundError, InstantiationException) as err:
            # A real mesh outside the repository is absent (Hydra wraps the error).
            cause = err if isinstance(err, FileNotFoundError) else err.__cause__
            if not isinstance(cause, FileNotFoundError):
                raise
            records.append({"env": str(env_name), "skipped": str(cause)})
            continue
        for k in bench.n_components:
            gmm = synthetic_mixtures(
                int(bench.n_configs),
                int(k),
                seed=int(bench.seed),
                sigma_along=float(bench.sigma_along),
                sigma_across=float(bench.sigma_across),
            )
            timing = time_collision_bound(gmm, env, repeats=int(bench.repeats))
            _, counts = component_bounds(gmm, env)
            records.append(
                {
                    "env": str(env_name),
                    "triangles": env.n_triangles,
                    "K": int(k),
                    "configs": gmm.batch_size,
                    **timing,
                    "mean_halfspaces_per_component": float(counts.mean()),
                }
            )
    return records
