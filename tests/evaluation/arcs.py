"""Synthetic arc data with true backbones, a robot whose physics is the exact arc, and a tiny
trained MDN: the inputs of the evaluation tests (``evaluate_model`` and its report)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from tdcr_mdn.data import write_split
from tdcr_mdn.data.toy import arc_points
from tdcr_mdn.evaluation import EvaluationSettings
from tdcr_mdn.models import MixtureDensityNetwork

LENGTH, TENDON_RADIUS, NOISE = 0.2, 0.01, 1.5e-3
ROBOT = {"name": "arc_test", "n_tendons": 4}


def _bend(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    phi = 2 * np.pi * np.arange(d.shape[1]) / d.shape[1]
    pull = d @ np.stack((np.cos(phi), np.sin(phi)), axis=1) * (2.0 / d.shape[1])
    return np.hypot(pull[:, 0], pull[:, 1]) / TENDON_RADIUS, np.arctan2(pull[:, 1], pull[:, 0])


def nominal_backbones(d: np.ndarray, n_nodes: int = 41) -> np.ndarray:
    """The arc each displacement commands, ``[B, n_nodes, 3]`` m (no hysteresis)."""
    angle, direction = _bend(np.asarray(d, dtype=np.float64))
    s = np.broadcast_to(np.linspace(0.0, LENGTH, n_nodes), (len(d), n_nodes))
    return arc_points(angle, direction, s, LENGTH)


def write_arc_split(
    path: Path,
    n_configs: int,
    *,
    seed: int,
    hysteresis: float = 0.15,
    n_trials: int = 2,
    points_per_trial: int = 150,
    backbones: bool = True,
    robot: dict | None = None,
) -> Path:
    """Arcs bent by ``(1 +- hysteresis)`` per trial, points uniform along the arc plus
    isotropic noise ``NOISE``; ``backbones.npy`` holds each trial's true arc."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 0.006, size=(n_configs, 4))
    angle, direction = _bend(d)
    factors = np.linspace(1 - hysteresis, 1 + hysteresis, n_trials)
    nodes = np.broadcast_to(np.linspace(0.0, LENGTH, 41), (n_configs, 41))
    true = np.stack([arc_points(angle * f, direction, nodes, LENGTH) for f in factors], 1)
    points, trial = [], []
    for m, f in enumerate(factors):
        s = rng.uniform(0.0, LENGTH, size=(n_configs, points_per_trial))
        pts = arc_points(angle * f, direction, s, LENGTH)
        points.append(pts + NOISE * rng.standard_normal(pts.shape))
        trial.append(np.full((n_configs, points_per_trial), m, dtype=np.int32))
    per = n_trials * points_per_trial
    write_split(
        path,
        configs=d.astype(np.float32),
        offsets=np.arange(n_configs + 1, dtype=np.int64) * per,
        points=np.concatenate(points, 1).reshape(-1, 3).astype(np.float32),
        trial=np.concatenate(trial, 1).reshape(-1),
        meta={"source": "simulated", "seed": seed, "robot": robot or ROBOT},
        backbones=true.astype(np.float32) if backbones else None,
    )
    return path


class ArcRobot:
    """A robot whose physics models are the exact commanded arcs (a perfect baseline)."""

    n_tendons = 4

    def constant_curvature(self, d: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(nominal_backbones(d))

    def solve_displacements(self, d: np.ndarray, check_limits: bool = True) -> SimpleNamespace:
        positions = torch.from_numpy(nominal_backbones(d))
        positions[0] = math.nan  # the first configuration "does not converge"
        return SimpleNamespace(positions=positions)


def train_network(split, k: int, steps: int = 250, seed: int = 0) -> MixtureDensityNetwork:
    torch.manual_seed(seed)
    d = np.asarray(split.configs, dtype=np.float64)
    points = np.asarray(split.points, dtype=np.float64)
    net = MixtureDensityNetwork(
        4,
        k,
        width=32,
        depth=2,
        input_mean=d.mean(0),
        input_scale=d.std(0),
        output_mean=points.mean(0),
        output_scale=points.std(0),
        robot_config=split.meta["robot"],
    )
    clouds = torch.from_numpy(np.array(split.points, dtype=np.float32).reshape(len(d), -1, 3))
    dd = torch.from_numpy(d.astype(np.float32))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = torch.randint(0, clouds.shape[1], (96,), generator=gen)
        loss = -net.mixture(dd).log_prob(clouds[:, idx]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net.eval()


SETTINGS = EvaluationSettings(
    hdr_samples=2048, oracle_points=200, shape_samples=600, figure_samples=300, latency_repeats=3
)
