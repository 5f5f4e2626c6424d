# tdcr-demo: solve a handful of displacement configurations with gravity on and draw them.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - robot: tdcr_4tendon
  - override hydra/help: demo   # tdcr-demo --help

# Tendon displacements in millimetres (positive = pulled), one row per configuration,
# columns in the order of robot.tendons (three straight at 0/120/240 deg, then the helix).
configurations_mm:
  - [0.0, 0.0, 0.0, 0.0]
  - [6.0, 0.0, 0.0, 0.0]
  - [0.0, 10.0, 0.0, 0.0]
  - [0.0, 0.0, 14.0, 0.0]
  - [0.0, 0.0, 0.0, 8.0]
  - [8.0, 4.0, -2.0, 3.0]
# compute threads of the solve (null: torch's default, all cores)
threads: null
figure: ${paths.reports_dir}/robot_demo.png
summary: ${paths.reports_dir}/robot_demo.json
