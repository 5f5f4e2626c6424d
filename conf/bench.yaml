# tdcr-bench <target>: conf/bench/<target>.yaml names the benchmark function and its knobs.
defaults:
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - robot: tdcr_4tendon
  - uncertainty: hysteresis
  - sensor: d405_pair
  - data: default
  - bench: robot

# torch intra-op threads (null: torch's default, all cores).
threads: null
