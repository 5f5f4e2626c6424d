# tdcr-simulate: the simulated lab -> <paths.data_dir>/<data.name>/{train,test}.
# `tdcr-simulate data=nano paths.data_dir=/some/dir uncertainty=none` etc.
defaults:
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - robot: tdcr_4tendon
  - uncertainty: hysteresis
  - sensor: d405_pair
  - optional lab: ${robot}  # the robot's own lab set-up (conf/lab/<robot>.yaml)
  - data: default
  - override hydra/help: simulate   # tdcr-simulate --help

progress: true          # tqdm progress bars
# compute threads (torch and BLAS) for the rod solver (null: the defaults, all cores). One
# thread is 2-3x faster here: the solver's batches are small enough that thread hand-offs
# dominate, and the machine is shared.
threads: 1
figure:
  split: test           # which split's configuration is drawn
  config: 0             # its index in that split
  path: ${paths.reports_dir}/simulate_${data.name}.png
summary: ${paths.reports_dir}/simulate_${data.name}.json

# MLflow experiment <tracking.project>/simulate (conf/tracking/default.yaml)
tracking:
  kind: simulate
