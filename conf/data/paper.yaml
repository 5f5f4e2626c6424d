# The seed paper's sizes: 2,277 training and 253 test configurations, 10 starts each.
defaults:
  - schema
  - _self_

name: paper
grid_points: 8          # per tendon -> 4,096 candidate targets
n_configs: 2530         # 2,277 train + 253 test
n_test: 253
n_starts: 10
seed: 0
shard_size: 16
feasibility_batch: 512
path_step: 1.0e-4       # m
