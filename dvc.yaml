# The pipeline: each stage is one entry point with explicit deps, params and outs.
# `make run` (= `dvc repro`) rebuilds whatever changed.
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
