# MLflow: embedded SQLite store in the project; MLFLOW_TRACKING_URI overrides it.
# MLflow stores artifact locations as absolute paths; a copied or moved project re-points
# those under the store's folder to the copy when a stage first opens it
# (tdcr_mdn.tracking.locations), so the copy never writes into the original's mlartifacts/.
defaults:
  - schema
  - _self_

uri: sqlite:///${paths.root_dir}/mlflow.db
artifact_location: ${paths.root_dir}/mlartifacts
experiment: tdcr-mdn
enabled: true
