# The pipeline: simulate -> train (K = 1..10) -> evaluate -> plan, plus the robot demo.
# Each stage is one command line with explicit deps, params and outs; `make run` is
# `dvc repro`, which rebuilds whatever changed. Outputs live at fixed paths (paths.*).
#
# deps: a stage's code is exactly what its command line imports (and what its config
# instantiates), a folder only where the stage imports all of it; tests/test_dvc.py checks
# this and prints the list to use when the code moves. params: the config group files the
# command composes, whole; its primary config by the keys that change the outputs (not
# threads, progress bars, force or the MLflow registry).
stages:
  demo:
    cmd: tdcr-demo
    deps:
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/demo.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/figures.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/threads.py
    params:
      - conf/demo.yaml:
          - configurations_mm
          - figure
          - summary
      - conf/robot/tdcr_4tendon.yaml:
    outs:
      - reports/robot_demo.png:
          cache: false
    metrics:
      - reports/robot_demo.json:
          cache: false

  simulate:
    cmd: tdcr-simulate data=default
    deps:
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/simulate.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/cleaning.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/sim
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking/__init__.py
      - src/tdcr_mdn/tracking/flatten.py
      - src/tdcr_mdn/tracking/runs.py
      - src/tdcr_mdn/tracking/tags.py
    params:
      - conf/simulate.yaml:
          - figure
          - summary
      - conf/data/default.yaml:
      - conf/robot/tdcr_4tendon.yaml:
      - conf/uncertainty/hysteresis.yaml:
      - conf/sensor/d405_pair.yaml:
    outs:
      - data/default
      - reports/simulate_default.png:
          cache: false
    metrics:
      - reports/simulate_default.json:
          cache: false

  train:
    cmd: tdcr-train -m sweep=n_components data=default hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
    deps:
      - data/default
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/callbacks.py
      - src/tdcr_mdn/cli/train.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/datamodule.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/models
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking
      - src/tdcr_mdn/training/__init__.py
      - src/tdcr_mdn/training/fit.py
      - src/tdcr_mdn/training/job.py
      - src/tdcr_mdn/training/sweep.py
      - src/tdcr_mdn/training/train.py
    params:
      - conf/train.yaml:
          - n_figure_configs
          - outputs
          - seed
          - selection
          - sweep_name
      - conf/sweep/n_components.yaml:
      - conf/data/default.yaml:
      - conf/datamodule/clouds.yaml:
      - conf/model/mdn.yaml:
      - conf/callbacks/default.yaml:
      - conf/trainer/cpu.yaml:
    outs:
      # persist: an interrupted sweep resumes from its checkpoints instead of starting over
      # (jobs are keyed by their parameters and the data's hashes, so stale models are not reused).
      - models/n_components:
          persist: true
      # persist: the samples figures belong to finished jobs, which a re-run skips
      - reports/figures/train:
          cache: false
          persist: true
    metrics:
      - reports/sweep.json:
          cache: false
    plots:
      - reports/plots/nll_vs_k.csv:
          cache: false
          x: n_components
          y: val_nll

  evaluate:
    cmd: tdcr-evaluate data=default
    deps:
      - data/default
      - models/n_components
      - reports/sweep.json
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/bench/__init__.py
      - src/tdcr_mdn/bench/mdn.py
      - src/tdcr_mdn/bench/measure.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/evaluate.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/evaluation
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/models/__init__.py
      - src/tdcr_mdn/models/actuation.py
      - src/tdcr_mdn/models/actuation_kernels.py
      - src/tdcr_mdn/models/collapse.py
      - src/tdcr_mdn/models/fast.py
      - src/tdcr_mdn/models/limits.py
      - src/tdcr_mdn/models/mixture.py
      - src/tdcr_mdn/models/network.py
      - src/tdcr_mdn/models/torch_files.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking
    params:
      - conf/evaluate.yaml:
          - bench_report
          - checkpoint
          - metrics
          - oracle
          - outputs
          - per_k
          - seed
          - split
          - split_path
          - train_split_path
      - conf/data/default.yaml:
      - conf/robot/tdcr_4tendon.yaml:
    outs:
      - reports/eval:
          cache: false
    metrics:
      - reports/eval.json:
          cache: false
    plots:
      - reports/plots/eval_reliability.csv:
          cache: false
          x: level
          y: coverage
      - reports/plots/eval_reliability_all.csv:
          cache: false
      - reports/plots/eval_per_k.csv:
          cache: false
          x: n_components
          y: calibration_error

  plan:
    cmd: tdcr-plan env=cavity
    deps:
      - models/risk/actuation.pt
      - models/n_components
      - reports/sweep.json
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/plan.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/models/__init__.py
      - src/tdcr_mdn/models/actuation.py
      - src/tdcr_mdn/models/actuation_kernels.py
      - src/tdcr_mdn/models/fast.py
      - src/tdcr_mdn/models/limits.py
      - src/tdcr_mdn/models/mixture.py
      - src/tdcr_mdn/models/network.py
      - src/tdcr_mdn/models/torch_files.py
      - src/tdcr_mdn/planning/__init__.py
      - src/tdcr_mdn/planning/bound.py
      - src/tdcr_mdn/planning/cache.py
      - src/tdcr_mdn/planning/cavity.py
      - src/tdcr_mdn/planning/collider.py
      - src/tdcr_mdn/planning/compare.py
      - src/tdcr_mdn/planning/environment.py
      - src/tdcr_mdn/planning/figures.py
      - src/tdcr_mdn/planning/geometry.py
      - src/tdcr_mdn/planning/holes.py
      - src/tdcr_mdn/planning/lazy_prm.py
      - src/tdcr_mdn/planning/objectives.py
      - src/tdcr_mdn/planning/optimize.py
      - src/tdcr_mdn/planning/pipeline.py
      - src/tdcr_mdn/planning/prm.py
      - src/tdcr_mdn/planning/report.py
      - src/tdcr_mdn/planning/risk.py
      - src/tdcr_mdn/planning/risk_kernels.py
      - src/tdcr_mdn/planning/risk_validation.py
      - src/tdcr_mdn/planning/rollouts.py
      - src/tdcr_mdn/planning/search.py
      - src/tdcr_mdn/planning/stats.py
      - src/tdcr_mdn/planning/tasks.py
      - src/tdcr_mdn/planning/triangle_index.py
      - src/tdcr_mdn/planning/validation.py
      - src/tdcr_mdn/planning/validity.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/sim/__init__.py
      - src/tdcr_mdn/sim/hysteresis.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking
    params:
      - conf/plan.yaml:
          - checkpoint
          - fast_predictor
          - figures
          - outputs
          - risk_model
          - tasks
          - validation
      - conf/robot/tdcr_4tendon.yaml:
      - conf/uncertainty/hysteresis.yaml:
      - conf/env/cavity.yaml:
      - conf/planner/prm_bo.yaml:
    outs:
      - reports/plan:
          cache: false
    metrics:
      - reports/plan.json:
          cache: false

  train_risk:
    cmd: tdcr-train-risk data=default
    deps:
      - data/default
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/train_risk.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/models/__init__.py
      - src/tdcr_mdn/models/actuation.py
      - src/tdcr_mdn/models/actuation_kernels.py
      - src/tdcr_mdn/models/fast.py
      - src/tdcr_mdn/models/figures.py
      - src/tdcr_mdn/models/limits.py
      - src/tdcr_mdn/models/mixture.py
      - src/tdcr_mdn/models/network.py
      - src/tdcr_mdn/models/torch_files.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/inverse.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking/__init__.py
      - src/tdcr_mdn/tracking/flatten.py
      - src/tdcr_mdn/tracking/registry.py
      - src/tdcr_mdn/tracking/runs.py
      - src/tdcr_mdn/tracking/tags.py
      - src/tdcr_mdn/training/__init__.py
      - src/tdcr_mdn/training/risk.py
    params:
      - conf/train_risk.yaml:
          - actuation
          - fit
          - outputs
          - seed
          - split_path
      - conf/data/default.yaml:
      - conf/robot/tdcr_4tendon.yaml:
    outs:
      - models/risk/actuation.pt
      - models/risk/fitted_captures.npz
      - reports/figures/risk:
          cache: false
    metrics:
      - reports/risk_model.json:
          cache: false

  risk:
    cmd: tdcr-risk
    deps:
      - models/risk/actuation.pt
      - models/n_components
      - reports/sweep.json
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/risk.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/models/__init__.py
      - src/tdcr_mdn/models/actuation.py
      - src/tdcr_mdn/models/actuation_kernels.py
      - src/tdcr_mdn/models/fast.py
      - src/tdcr_mdn/models/limits.py
      - src/tdcr_mdn/models/mixture.py
      - src/tdcr_mdn/models/network.py
      - src/tdcr_mdn/models/torch_files.py
      - src/tdcr_mdn/planning/__init__.py
      - src/tdcr_mdn/planning/bound.py
      - src/tdcr_mdn/planning/cache.py
      - src/tdcr_mdn/planning/cavity.py
      - src/tdcr_mdn/planning/collider.py
      - src/tdcr_mdn/planning/compare.py
      - src/tdcr_mdn/planning/environment.py
      - src/tdcr_mdn/planning/figures.py
      - src/tdcr_mdn/planning/geometry.py
      - src/tdcr_mdn/planning/holes.py
      - src/tdcr_mdn/planning/lazy_prm.py
      - src/tdcr_mdn/planning/objectives.py
      - src/tdcr_mdn/planning/optimize.py
      - src/tdcr_mdn/planning/pipeline.py
      - src/tdcr_mdn/planning/prm.py
      - src/tdcr_mdn/planning/risk.py
      - src/tdcr_mdn/planning/risk_kernels.py
      - src/tdcr_mdn/planning/risk_validation.py
      - src/tdcr_mdn/planning/rollouts.py
      - src/tdcr_mdn/planning/search.py
      - src/tdcr_mdn/planning/stats.py
      - src/tdcr_mdn/planning/tasks.py
      - src/tdcr_mdn/planning/triangle_index.py
      - src/tdcr_mdn/planning/validation.py
      - src/tdcr_mdn/planning/validity.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/config.py
      - src/tdcr_mdn/robot/constant_curvature.py
      - src/tdcr_mdn/robot/geometry.py
      - src/tdcr_mdn/robot/kernel_local.py
      - src/tdcr_mdn/robot/kernels.py
      - src/tdcr_mdn/robot/lie.py
      - src/tdcr_mdn/robot/robot.py
      - src/tdcr_mdn/robot/routing.py
      - src/tdcr_mdn/robot/statics.py
      - src/tdcr_mdn/sim/__init__.py
      - src/tdcr_mdn/sim/hysteresis.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking
    params:
      - conf/risk.yaml:
          - checkpoint
          - clearance
          - environments
          - margin
          - max_body_step
          - motions
          - n_rollouts
          - n_samples
          - outputs
          - resolution_paths
          - risk_model
          - seed
      - conf/robot/tdcr_4tendon.yaml:
      - conf/uncertainty/hysteresis.yaml:
      - conf/env/cavity.yaml:
      - conf/env/obstacle.yaml:
      - conf/env/collapse.yaml:
      - conf/env/effusion.yaml:
    outs:
      - reports/risk:
          cache: false
    metrics:
      - reports/risk.json:
          cache: false
