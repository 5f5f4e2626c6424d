# tdcr-bench plan: time of the point bound (the bound on the probability that a point drawn
# from the mixture lies outside free space) per configuration (target <= 2 ms for K = 5
# against a ~6,000-triangle mesh on one core), on synthetic body-shaped mixtures.
# Environments whose mesh file is absent (../shared/data) are reported as skipped.
defaults:
  - /env@run.envs.cavity: cavity
  - /env@run.envs.collapse: collapse
  - /env@run.envs.effusion: effusion
  - _self_

name: plan
run:
  _target_: tdcr_mdn.bench.plan.run_benchmark
  _recursive_: false   # the environments are built one by one inside (absent meshes skip)
  _convert_: all
  n_configs: 256
  n_components: [1, 5, 10]
  repeats: 3
  seed: 0
  sigma_along: 0.012   # m, component spread along the body
  sigma_across: 0.002  # m, across it
