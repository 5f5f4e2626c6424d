# MLflow: embedded SQLite store in the project; MLFLOW_TRACKING_URI overrides it.
defaults:
  - schema
  - _self_

uri: sqlite:///${paths.root_dir}/mlflow.db
artifact_location: ${paths.root_dir}/mlartifacts
experiment: tdcr-mdn
enabled: true
