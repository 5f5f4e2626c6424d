# @package _global_
# tdcr-train -m sweep=n_components : K = 1..10, children k01 .. k10 under one parent run.
sweep_name: n_components
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.n_components: range(1,11)
