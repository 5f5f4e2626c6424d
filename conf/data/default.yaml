# What `make run` builds: a few minutes on 2 cores, enough for the MDN sweep.
name: default
grid_points: 6          # per tendon -> 1,296 candidate targets
n_configs: 400          # targets kept (train + test)
n_test: 40
n_starts: 8             # random start configurations (trials) per target
seed: 0
shard_size: 16
feasibility_batch: 216
path_step: 1.0e-4       # m
