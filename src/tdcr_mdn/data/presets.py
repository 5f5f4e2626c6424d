"""Data-set presets (``conf/data/*.yaml``): how large a simulated data set is, and its seed.

The preset's ``name`` is also the folder the data set lives in
(``<paths.data_dir>/<name>/{train,test}``), which the training datamodule reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tdcr_mdn.config import path_name


@dataclass
class DataPreset:
    """Sizes and seeds of one data-set preset: the schema of ``conf/data/*.yaml``
    (registered as ``data/schema``), what ``tdcr_mdn.sim.protocol`` generates.

    Attributes:
        name: preset name; the data set is written to ``<data_dir>/<name>/{train,test}``.
        grid_points: grid points per tendon over the displacement box (one value for all).
        max_grid_size: most candidate targets: a robot with so many tendons that
            ``grid_points ** T`` exceeds it gets the largest per-tendon count that stays
            within it (:meth:`points_per_tendon`), so a preset scales to any tendon count
            (the four-tendon reference robot's 8 ** 4 is below it; six tendons get 5 ** 6).
        n_configs: successful target configurations to keep (train + test).
        n_test: of which test configurations.
        n_starts: random start configurations (trials) per target, M.
        seed: seed of every random draw.
        shard_size: target configurations per trial shard (n_starts trials each).
        feasibility_batch: grid points per feasibility shard.
        path_step: sampling of the commanded path, m (a straight move is exact at any step).
    """

    name: str
    grid_points: int = 5
    max_grid_size: int = 20000
    n_configs: int = 100
    n_test: int = 10
    n_starts: int = 8
    seed: int = 0
    shard_size: int = 16
    feasibility_batch: int = 128
    path_step: float = 1e-4

    def __post_init__(self) -> None:
        path_name("data.name", self.name)  # the data set's folder under paths.data_dir
        for key in (
            "grid_points",
            "max_grid_size",
            "n_configs",
            "n_starts",
            "shard_size",
            "feasibility_batch",
        ):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"data.{key}={value!r}: must be an integer >= 1")
        if self.grid_points < 2:
            raise ValueError(f"data.grid_points={self.grid_points}: need >= 2 per tendon")
        if self.max_grid_size < 2:
            raise ValueError(f"data.max_grid_size={self.max_grid_size}: need >= 2 candidates")
        if not isinstance(self.n_test, int) or not 0 <= self.n_test < self.n_configs:
            raise ValueError(
                f"data.n_test={self.n_test!r}: must be an integer in "
                f"[0, n_configs={self.n_configs})"
            )
        if not math.isfinite(self.path_step) or self.path_step <= 0:
            raise ValueError(f"data.path_step={self.path_step}: must be a positive length (m)")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"data.seed={self.seed!r}: must be an integer >= 0")

    def points_per_tendon(self, n_tendons: int) -> int:
        """Grid points per tendon for a robot with ``n_tendons`` tendons: ``grid_points``,
        or fewer (at least 2) where ``grid_points ** n_tendons`` exceeds ``max_grid_size``."""
        points = self.grid_points
        while points > 2 and points**n_tendons > self.max_grid_size:
            points -= 1
        return points
