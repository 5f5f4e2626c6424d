# Per-epoch curves into the job's MLflow run. tdcr_mdn.training.fit fills in run_id and
# builds it as its subclass ResumableMLFlowLogger: on a resume, a step the run already
# holds is not logged again.
_target_: lightning.pytorch.loggers.MLFlowLogger
experiment_name: ${tracking.experiment}
tracking_uri: ${tracking.uri}
log_model: false
