# Fixed output locations (DVC tracks these; Hydra's timestamped folders hold logs only).
# Relative paths are relative to the directory the command is run from.
defaults:
  - schema
  - _self_

root_dir: .
data_dir: ${paths.root_dir}/data
models_dir: ${paths.root_dir}/models
reports_dir: ${paths.root_dir}/reports
cache_dir: ${paths.root_dir}/.cache/tdcr
# the K sweep's summary (written by `tdcr-train -m sweep=n_components`; evaluate, plan and
# `tdcr-bench mdn` take their model from it)
sweep_summary: ${paths.reports_dir}/sweep.json
