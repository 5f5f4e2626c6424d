# tdcr-bench plan: time of the collision bound per configuration (target <= 2 ms for
# K = 5 against a ~6,000-triangle mesh on one core), on synthetic body-shaped mixtures.
# Environments whose mesh file is absent (../shared/data) are reported as skipped.
defaults:
  - /env@envs.cavity: cavity
  - /env@envs.collapse: collapse
  - /env@envs.effusion: effusion
  - _self_

name: plan
target: "tdcr_mdn.bench.plan:run_benchmark"
n_configs: 256
n_components: [1, 5, 10]
repeats: 3
seed: 0
sigma_along: 0.012   # m, component spread along the body
sigma_across: 0.002  # m, across it
