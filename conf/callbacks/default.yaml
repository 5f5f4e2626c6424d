# best.ckpt (lowest val/nll) and last.ckpt (what a rerun resumes from) in the job folder;
# early stopping on val/nll. last.ckpt is written at the start of every epoch and at the
# end (tdcr_mdn.training.fit.LastCheckpoint): Lightning's save_last would rewrite it only
# when best.ckpt improves, and before the epoch's train metrics are logged.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  monitor: val/nll
  mode: min
  filename: best
  save_last: false
  save_top_k: 1
  auto_insert_metric_name: false
  enable_version_counter: false
last_checkpoint:
  _target_: tdcr_mdn.training.fit.LastCheckpoint
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/nll
  mode: min
  patience: 15
  min_delta: 0.001
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
