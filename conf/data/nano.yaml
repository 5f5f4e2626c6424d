# Tiny data set for tests and smoke runs: seconds on one core.
defaults:
  - schema
  - _self_

name: nano
grid_points: 3          # per tendon over the displacement box -> 81 candidates
n_configs: 8            # targets kept (train + test)
n_test: 2
n_starts: 4             # random start configurations (trials) per target
seed: 0
shard_size: 4           # targets per trial shard
feasibility_batch: 81   # grid points per feasibility shard
path_step: 1.0e-4       # m, commanded-path sampling for the hysteresis
