# best.ckpt (lowest val/nll) and last.ckpt in the job folder; early stopping on val/nll.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  monitor: val/nll
  mode: min
  filename: best
  save_last: true
  save_top_k: 1
  auto_insert_metric_name: false
  enable_version_counter: false
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/nll
  mode: min
  patience: 15
  min_delta: 0.001
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
