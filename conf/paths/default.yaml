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
# every multirun's summary, <sweeps_dir>/<sweep_name>.json (`tdcr-train -m sweep=n_components`
# writes n_components.json); evaluate, plan, risk and `tdcr-bench mdn` read the one their
# checkpoint.sweep names
sweeps_dir: ${paths.reports_dir}/sweeps
