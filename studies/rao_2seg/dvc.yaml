# The second robot's study: `make rao` (= `dvc repro studies/rao_2seg/dvc.yaml`, then
# `make rao-numbers`). The two-segment, six-tendon benchmark robot of Rao et al. 2021
# (conf/robot/rao_2seg.yaml; its camera rig and tendon friction: conf/lab/rao_2seg.yaml)
# through simulate, the K = 1..10 sweep, the evaluation and the Cosserat benchmark on the
# default data preset, which scales to six tendons (data.max_grid_size: 5 grid points per
# tendon), answering the seed paper's question of how many components another robot needs.
# Its files live under names of their own (conf/paths/rao_2seg.yaml: data/rao_2seg,
# models/rao_2seg, reports/rao_2seg), so nothing of `make run` is replaced. MLflow:
# experiments tdcr-mdn-rao_2seg/<kind> (the sweep's own parent run), registered model
# tdcr-mdn-rao_2seg.
#
# Every stage runs in the repository's root (wdir), so its paths are the repository's.
# Its deps, params, outs and metrics follow the rules of the root dvc.yaml (tests/test_dvc.py
# checks every pipeline). The commands are fixed: change a setting in conf/ or here.
stages:
  simulate_rao:
    wdir: ../..
    cmd: >-
      tdcr-simulate robot=rao_2seg paths=rao_2seg data=default
      tracking.project=tdcr-mdn-rao_2seg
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
      - conf/robot/rao_2seg.yaml:
      - conf/lab/rao_2seg.yaml:
      - conf/uncertainty/hysteresis.yaml:
      - conf/sensor/d405_pair.yaml:
    outs:
      - data/rao_2seg/default
      - reports/rao_2seg/simulate_default.json:
          cache: false
      - reports/rao_2seg/simulate_default.png:
          cache: false
    metrics:
      - reports/rao_2seg/metrics/simulate_default.json:
          cache: false

  # the K = 1..10 sweep, one MLflow parent run for this robot; the selected model is
  # registered as tdcr-mdn-rao_2seg
  train_rao:
    wdir: ../..
    cmd: >-
      tdcr-train -m sweep=n_components paths=rao_2seg data=default
      hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1
      registry.name=tdcr-mdn-rao_2seg tracking.project=tdcr-mdn-rao_2seg
    deps:
      - data/rao_2seg/default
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
      - models/rao_2seg/n_components:
          persist: true
      - reports/rao_2seg/figures/train/n_components:
          cache: false
          persist: true
      - reports/rao_2seg/plots/nll_vs_k/n_components.csv:
          cache: false
      - reports/rao_2seg/sweeps/n_components.json:
          cache: false
    metrics:
      - reports/rao_2seg/sweeps/metrics/n_components.json:
          cache: false

  # the selected model on the test split: NLL, calibration, oracle gap, both physics
  # baselines (noise-free Cosserat and piecewise constant curvature), shape errors
  evaluate_rao:
    wdir: ../..
    cmd: >-
      tdcr-evaluate robot=rao_2seg paths=rao_2seg data=default
      tracking.project=tdcr-mdn-rao_2seg
    deps:
      - data/rao_2seg/default
      - models/rao_2seg/n_components
      - reports/rao_2seg/sweeps/n_components.json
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
      - conf/robot/rao_2seg.yaml:
    outs:
      - reports/rao_2seg/eval:
          cache: false
      - reports/rao_2seg/eval.json:
          cache: false
      - reports/rao_2seg/plots/eval_per_k.csv:
          cache: false
      - reports/rao_2seg/plots/eval_reliability.csv:
          cache: false
      - reports/rao_2seg/plots/eval_reliability_all.csv:
          cache: false
    metrics:
      - reports/rao_2seg/metrics/eval.json:
          cache: false

  # the Cosserat solver's throughput on this robot (`tdcr-bench robot robot=rao_2seg`):
  # tension- and displacement-controlled solves at batch 1, 100 and 10,000, one thread
  bench_rao:
    wdir: ../..
    cmd: >-
      tdcr-bench bench=robot robot=rao_2seg paths=rao_2seg threads=1
      tracking.project=tdcr-mdn-rao_2seg
    deps:
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/bench/__init__.py
      - src/tdcr_mdn/bench/measure.py
      - src/tdcr_mdn/bench/robot.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/bench.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/cleaning.py
      - src/tdcr_mdn/data/format.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/io.py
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
      - src/tdcr_mdn/sim/sensor.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking/__init__.py
      - src/tdcr_mdn/tracking/experiments.py
      - src/tdcr_mdn/tracking/flatten.py
      - src/tdcr_mdn/tracking/locations.py
      - src/tdcr_mdn/tracking/runs.py
      - src/tdcr_mdn/tracking/tags.py
    params:
      - conf/bench.yaml:
          - gemm_size
      - conf/bench/robot.yaml:
      - conf/robot/rao_2seg.yaml:
      - conf/lab/rao_2seg.yaml:
      - conf/uncertainty/hysteresis.yaml:
      - conf/sensor/d405_pair.yaml:
    outs:
      - reports/rao_2seg/bench/robot.json:
          cache: false

  # the same benchmark of the reference robot, in the same run and on the same machine
  bench_rao_reference:
    wdir: ../..
    cmd: >-
      tdcr-bench bench=robot bench.name=robot_tdcr_4tendon paths=rao_2seg threads=1
      tracking.project=tdcr-mdn-rao_2seg
    deps:
      - src/tdcr_mdn/__init__.py
      - src/tdcr_mdn/bench/__init__.py
      - src/tdcr_mdn/bench/measure.py
      - src/tdcr_mdn/bench/robot.py
      - src/tdcr_mdn/cli/__init__.py
      - src/tdcr_mdn/cli/bench.py
      - src/tdcr_mdn/config.py
      - src/tdcr_mdn/data/__init__.py
      - src/tdcr_mdn/data/cleaning.py
      - src/tdcr_mdn/data/format.py
      - src/tdcr_mdn/data/presets.py
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/io.py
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
      - src/tdcr_mdn/sim/sensor.py
      - src/tdcr_mdn/threads.py
      - src/tdcr_mdn/tracking/__init__.py
      - src/tdcr_mdn/tracking/experiments.py
      - src/tdcr_mdn/tracking/flatten.py
      - src/tdcr_mdn/tracking/locations.py
      - src/tdcr_mdn/tracking/runs.py
      - src/tdcr_mdn/tracking/tags.py
    params:
      - conf/bench.yaml:
          - gemm_size
      - conf/bench/robot.yaml:
      - conf/robot/tdcr_4tendon.yaml:
      - conf/uncertainty/hysteresis.yaml:
      - conf/sensor/d405_pair.yaml:
    outs:
      - reports/rao_2seg/bench/robot_tdcr_4tendon.json:
          cache: false

plots:
  - rao_nll_vs_k:
      template: nll_vs_k
      title: "rao_2seg, K sweep: validation and test NLL per K (dashed: the selected K)"
      x: n_components
      y:
        ../../reports/rao_2seg/plots/nll_vs_k/n_components.csv: [val_nll, test_nll]
      x_label: "K (mixture components)"
      y_label: "NLL (nats per point, metres)"
  - rao_eval_reliability_all:
      template: coverage_by_model
      title: "rao_2seg: HDR coverage against its level, every model and K (test split)"
      x: level
      y:
        ../../reports/rao_2seg/plots/eval_reliability_all.csv: coverage
      x_label: "HDR level"
      y_label: "observed coverage"
