# tdcr-bench simulate: configurations/s and points/s of each data preset.
defaults:
  - /data@run.datasets.nano: nano
  - /data@run.datasets.default: default
  - /data@run.datasets.paper: paper
  - _self_

name: simulate
run:
  _target_: tdcr_mdn.bench.sim.run_benchmark
  _convert_: all
  robot: ${robot}
  uncertainty: ${uncertainty}
  sensor: ${sensor}
  presets: [nano, default, paper]   # timed, in order (names of `datasets` above)
  # Presets timed on a fraction and extrapolated: the feasibility phase runs in full, the
  # trial phase for `trial_shards` shards; the rest is scaled by the number of shards.
  extrapolate: [paper]
  trial_shards: 6
