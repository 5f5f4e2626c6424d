# What `make run` builds: a few minutes on 2 cores, enough for the MDN sweep.
# Grid spacing 50 mm / 6 = 8.3 mm per tendon: test configurations are grid points held out
# from training, so the spacing sets how far the MDN must interpolate (with 6 points per
# tendon, 10 mm steps, the slack corner of the box was poorly interpolated).
defaults:
  - schema
  - _self_

name: default
grid_points: 7          # per tendon -> 2,401 candidate targets
n_configs: 640          # targets kept (train + test)
n_test: 64
n_starts: 8             # random start configurations (trials) per target
seed: 0
shard_size: 16
feasibility_batch: 343
path_step: 1.0e-4       # m
