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

# torch intra-op threads: 1 by default (the figures are per core; on a busy 2-core machine
# two threads wait on each other); null = torch's default, all cores.
threads: 1
