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
  - data: default

progress: true          # tqdm progress bars
# torch intra-op threads for the rod solver (null: torch's default).
threads: null
figure:
  split: test           # which split's configuration is drawn
  config: 0             # its index in that split
  path: ${paths.reports_dir}/simulate_${data.name}.png
summary: ${paths.reports_dir}/simulate_${data.name}.json
