# Per-epoch curves as CSV in the job folder (tdcr_mdn.training.fit fills in save_dir).
_target_: lightning.pytorch.loggers.CSVLogger
save_dir: ${paths.models_dir}
name: csv
