# Fixed output locations (DVC tracks these; Hydra's timestamped folders hold logs only).
# Relative paths are relative to the directory the command is run from.
root_dir: .
data_dir: ${paths.root_dir}/data
models_dir: ${paths.root_dir}/models
reports_dir: ${paths.root_dir}/reports
cache_dir: ${paths.root_dir}/.cache/tdcr
