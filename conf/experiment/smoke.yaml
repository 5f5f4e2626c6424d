# @package _global_
# A few seconds end to end on the nano data set: tdcr-train experiment=smoke
defaults:
  - override /data: nano

sweep_name: smoke
n_figure_configs: 2
datamodule:
  batch_size: 16
  points_per_config: 64
  eval_points_per_config: 64
model:
  width: 32
  depth: 2
trainer:
  max_epochs: 2
registry:
  enabled: false
