# MLflow: embedded SQLite store in the project; MLFLOW_TRACKING_URI overrides it.
# One experiment per kind of work, <project>/<kind>: each primary config sets
# tracking.kind (simulate, sweeps, evaluate, plan, bench, risk); the pipeline's commands
# (dvc.yaml) pass tracking.project=tdcr-mdn, everything else (a command run by hand, a
# nano or smoke run, a test) goes to tdcr-mdn-adhoc/<kind>.
# MLflow stores artifact locations as absolute paths; a copied or moved project re-points
# those under the store's folder to the copy when a stage first opens it
# (tdcr_mdn.tracking.locations), so the copy never writes into the original's mlartifacts/.
defaults:
  - schema
  - _self_

uri: sqlite:///${paths.root_dir}/mlflow.db
artifact_location: ${paths.root_dir}/mlartifacts
project: tdcr-mdn-adhoc
experiment: ${tracking.project}/${tracking.kind}
enabled: true
