# The pipeline: simulate -> train (K = 1..10) -> evaluate -> plan, plus the robot demo.
# Each stage is one entry point with explicit deps, params and outs; `make run` is
# `dvc repro`, which rebuilds whatever changed. Outputs live at fixed paths (paths.*).
stages:
  demo:
    cmd: tdcr-demo
    deps:
      - src/tdcr_mdn/demo.py
      - src/tdcr_mdn/robot
    params:
      - conf/demo.yaml:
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
      - src/tdcr_mdn/simulate.py
      - src/tdcr_mdn/robot
      - src/tdcr_mdn/sim
      - src/tdcr_mdn/data/split.py
      - src/tdcr_mdn/io.py
    params:
      - conf/simulate.yaml:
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
      - src/tdcr_mdn/train.py
      - src/tdcr_mdn/models
      - src/tdcr_mdn/data
    params:
      - conf/train.yaml:
      - conf/sweep/n_components.yaml:
      - conf/model/mdn.yaml:
      - conf/datamodule/clouds.yaml:
      - conf/trainer/cpu.yaml:
      - conf/callbacks/default.yaml:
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
      - src/tdcr_mdn/evaluate.py
      - src/tdcr_mdn/evaluation
      - src/tdcr_mdn/models
      - src/tdcr_mdn/robot
    params:
      - conf/evaluate.yaml:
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
      - models/n_components
      - reports/sweep.json
      - src/tdcr_mdn/plan.py
      - src/tdcr_mdn/planning
      - src/tdcr_mdn/models
      - src/tdcr_mdn/robot
      - src/tdcr_mdn/sim/hysteresis.py
    params:
      - conf/plan.yaml:
      - conf/env/cavity.yaml:
      - conf/planner/prm_bo.yaml:
      - conf/robot/tdcr_4tendon.yaml:
      - conf/uncertainty/hysteresis.yaml:
    outs:
      - reports/plan:
          cache: false
    metrics:
      - reports/plan.json:
          cache: false
