# @package _global_
# Debug: fit one fixed batch (train = val = test); the NLL must fall far.
# tdcr-train experiment=overfit_batch data=nano
sweep_name: debug_overfit
n_figure_configs: 2
datamodule:
  overfit_batches: 1
  batch_size: 8
  points_per_config: 256
  eval_points_per_config: 256
model:
  n_components: 3
  scheduler: null
  optimizer:
    lr: 0.003
callbacks:
  early_stopping: null
trainer:
  max_epochs: 300
  check_val_every_n_epoch: 50
registry:
  enabled: false
