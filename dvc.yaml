# The pipeline: simulate -> train (K = 1..10) -> evaluate -> plan, plus the robot demo.
# Each stage is one command line with explicit deps, params and outs; `make run` is
# `dvc repro`, which rebuilds whatever changed. Outputs live at fixed paths (paths.*).
#
# deps: a stage's code is exactly what its command line imports (and what its config
# instantiates), a folder only where the stage imports all of it; tests/test_dvc.py checks
# this and prints the list to use when the code moves. params: the config group files the
# command composes, whole; its primary config by the keys that change the outputs (not
# threads, progress bars, force or the MLflow registry), and its block of params.yaml: the
# keys `dvc exp run -S <stage>.<key>=<value>` sets, passed on as Hydra overrides
# (`key=${stage.key}`). metrics: the stage's headline file (reports/metrics/<name>.json,
# written beside its record reports/<name>.json, which is an out).
stages:
  demo:
    cmd: tdcr-demo
    deps:
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/demo.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/headline.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/anderson.py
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
      - reports/robot_demo.json:
          cache: false
      - reports/robot_demo.png:
          cache: false
    metrics:
      - reports/metrics/robot_demo.json:
          cache: false

  simulate:
    cmd: tdcr-simulate data=default tracking.project=tdcr-mdn
    deps:
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/simulate.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/cleaning.py
      - src/tdcr_mdn/data/format.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/headline.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/anderson.py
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
      - src/tdcr_mdn/tracking/experiments.py
      - src/tdcr_mdn/tracking/flatten.py
      - src/tdcr_mdn/tracking/locations.py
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
      - reports/simulate_default.json:
          cache: false
      - reports/simulate_default.png:
          cache: false
    metrics:
      - reports/metrics/simulate_default.json:
          cache: false

  train:
    cmd: >-
      tdcr-train -m sweep=n_components data=default hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
      seed=${train.seed}
      'model.n_components=${train.model.n_components}'
      model.width=${train.model.width}
      model.depth=${train.model.depth}
      model.optimizer.lr=${train.model.optimizer.lr}
      model.optimizer.weight_decay=${train.model.optimizer.weight_decay}
      datamodule.batch_size=${train.datamodule.batch_size}
      trainer.max_epochs=${train.trainer.max_epochs}
      tracking.project=tdcr-mdn
    deps:
      - data/default
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/callbacks.py
      - src/tdcr_mdn/cli/train.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/captures.py
      - src/tdcr_mdn/data/datamodule.py
      - src/tdcr_mdn/data/format.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/headline.py
      - src/tdcr_mdn/io.py
      - src/tdcr_mdn/models
      - src/tdcr_mdn/plotting.py
      - src/tdcr_mdn/robot/__init__.py
      - src/tdcr_mdn/robot/anderson.py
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
      - src/tdcr_mdn/training/ablation.py
      - src/tdcr_mdn/training/fit.py
      - src/tdcr_mdn/training/job.py
      - src/tdcr_mdn/training/sweep.py
      - src/tdcr_mdn/training/train.py
    params:
      - params.yaml:
          - train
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
      - reports/figures/train/n_components:
          cache: false
          persist: true
      - reports/plots/nll_vs_k/n_components.csv:
          cache: false
      - reports/sweeps/n_components.json:
          cache: false
    metrics:
      - reports/sweeps/metrics/n_components.json:
          cache: false

  evaluate:
    cmd: >-
      tdcr-evaluate data=default
      seed=${evaluate.seed}
      metrics.hdr_samples=${evaluate.metrics.hdr_samples}
      tracking.project=tdcr-mdn
    deps:
      - data/default
      - models/n_components
      - reports/sweeps/n_components.json
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/bench/__init__.py
      - src/tdcr_mdn/bench/mdn.py
      - src/tdcr_mdn/bench/measure.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/evaluate.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/captures.py
      - src/tdcr_mdn/data/format.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/evaluation
      - src/tdcr_mdn/headline.py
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
      - src/tdcr_mdn/robot/anderson.py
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
      - params.yaml:
          - evaluate
      - conf/evaluate.yaml:
          - bench_report
          - checkpoint
          - history_compare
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
      - reports/eval.json:
          cache: false
      - reports/plots/eval_per_k.csv:
          cache: false
      - reports/plots/eval_reliability.csv:
          cache: false
      - reports/plots/eval_reliability_all.csv:
          cache: false
    metrics:
      - reports/metrics/eval.json:
          cache: false

  plan:
    cmd: >-
      tdcr-plan env=cavity
      tasks.n_tasks=${plan.tasks.n_tasks}
      tasks.seed=${plan.tasks.seed}
      planner.prm.seed=${plan.planner.prm.seed}
      planner.prm.n_milestones=${plan.planner.prm.n_milestones}
      planner.search.objective=${plan.planner.search.objective}
      planner.search.seeds=${plan.planner.search.seeds}
      planner.optimizer.n_iterations=${plan.planner.optimizer.n_iterations}
      validation.n_rollouts=${plan.validation.n_rollouts}
      tracking.project=tdcr-mdn
    deps:
      - models/risk/actuation.pt
      - models/n_components
      - reports/sweeps/n_components.json
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/plan.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/headline.py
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
      - src/tdcr_mdn/planning/predictor.py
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
      - src/tdcr_mdn/robot/anderson.py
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
      - params.yaml:
          - plan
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
      - reports/plan.json:
          cache: false
    metrics:
      - reports/metrics/plan.json:
          cache: false

  train_risk:
    cmd: >-
      tdcr-train-risk data=default
      seed=${train_risk.seed}
      actuation.n_components=${train_risk.actuation.n_components}
      fit.iterations=${train_risk.fit.iterations}
      tracking.project=tdcr-mdn
    deps:
      - data/default
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/train_risk.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/captures.py
      - src/tdcr_mdn/data/format.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/headline.py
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
      - src/tdcr_mdn/robot/anderson.py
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
      - src/tdcr_mdn/tracking/experiments.py
      - src/tdcr_mdn/tracking/flatten.py
      - src/tdcr_mdn/tracking/locations.py
      - src/tdcr_mdn/tracking/registry.py
      - src/tdcr_mdn/tracking/runs.py
      - src/tdcr_mdn/tracking/tags.py
      - src/tdcr_mdn/training/__init__.py
      - src/tdcr_mdn/training/fit_noise.py
      - src/tdcr_mdn/training/risk.py
    params:
      - params.yaml:
          - train_risk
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
      - reports/risk_model.json:
          cache: false
    metrics:
      - reports/metrics/risk_model.json:
          cache: false

  risk:
    cmd: >-
      tdcr-risk
      seed=${risk.seed}
      n_rollouts=${risk.n_rollouts}
      motions.n_paths=${risk.motions.n_paths}
      tracking.project=tdcr-mdn
    deps:
      - models/risk/actuation.pt
      - models/n_components
      - reports/sweeps/n_components.json
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/risk.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/headline.py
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
      - src/tdcr_mdn/planning/predictor.py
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
      - src/tdcr_mdn/robot/anderson.py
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
      - params.yaml:
          - risk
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
      - reports/risk.json:
          cache: false
    metrics:
      - reports/metrics/risk.json:
          cache: false

# `dvc plots show` (offline: `make plots`). Each plot names its x, y, axis titles and title;
# the two custom templates are in .dvc/plots/ (nll_vs_k: validation and test NLL with the
# selected K marked; coverage_by_model: one reliability curve per model, the diagonal).
plots:
  - nll_vs_k:
      template: nll_vs_k
      title: "K sweep: validation and test NLL per K (dashed: the selected K)"
      x: n_components
      y:
        reports/plots/nll_vs_k/n_components.csv: [val_nll, test_nll]
      x_label: "K (mixture components)"
      y_label: "NLL (nats per point, metres)"
  - eval_reliability:
      title: "Selected model: HDR coverage against its level (test split)"
      x: level
      y:
        reports/plots/eval_reliability.csv: coverage
      x_label: "HDR level"
      y_label: "observed coverage"
  - eval_reliability_all:
      template: coverage_by_model
      title: "HDR coverage against its level, every model and K (test split)"
      x: level
      y:
        reports/plots/eval_reliability_all.csv: coverage
      x_label: "HDR level"
      y_label: "observed coverage"
  - eval_per_k_calibration:
      title: "Calibration error per K (test split)"
      x: n_components
      y:
        reports/plots/eval_per_k.csv: calibration_error
      x_label: "K (mixture components)"
      y_label: "calibration error (mean |coverage - level|)"
  - eval_per_k_nll:
      title: "Test NLL per K"
      x: n_components
      y:
        reports/plots/eval_per_k.csv: nll
      x_label: "K (mixture components)"
      y_label: "NLL (nats per point, metres)"
