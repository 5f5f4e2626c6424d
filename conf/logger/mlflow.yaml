# Per-epoch curves into the job's MLflow run (tdcr_mdn.training.fit fills in run_id).
_target_: lightning.pytorch.loggers.MLFlowLogger
experiment_name: ${tracking.experiment}
tracking_uri: ${tracking.uri}
log_model: false
