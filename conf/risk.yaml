# tdcr-risk: is the robot's collision probability (P_robot) calibrated? Near-contact motions
# in each environment, the whole-shape risk model against the simulated robot, with the
# paper's point bound and the noise-free Cosserat body (fixed margin) as baselines.
#   tdcr-risk                                  # make run's reduced set: cavity + obstacle
#   make risk-full                             # the full validation (README): 4 environments,
#                                              # 125 motions each, 200 rollouts per motion
defaults:
  - /schema/checkpoint@checkpoint
  - /schema/motions@motions
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - robot: tdcr_4tendon
  - uncertainty: hysteresis
  - optional lab: ${robot}  # the robot's own lab set-up (conf/lab/<robot>.yaml)
  - /env@envs.cavity: cavity
  - /env@envs.obstacle: obstacle
  - /env@envs.collapse: collapse
  - /env@envs.effusion: effusion
  - override hydra/help: risk   # tdcr-risk --help

seed: 0
threads: 1
environments: [cavity, obstacle]  # keys of envs to validate in (collapse, effusion: ../shared/data)
risk_model: ${paths.models_dir}/risk/actuation.pt  # file or MLflow URI (models:/tdcr-risk/1)
checkpoint:           # the MDN whose point bound is the paper's baseline
  uri: null
  k: null
  sweep: n_components # the sweep read: ${paths.sweeps_dir}/<sweep>.json

motions:              # tdcr_mdn.planning.risk_validation.PathSetSettings
  n_paths: 24         # per environment
  n_waypoints: 20
  span: 2.0e-3        # m of displacement along each straight motion
n_rollouts: 100       # simulated-robot rollouts per motion (the truth)
n_samples: 1000       # risk-model samples per motion
clearance: 0.0        # m: a body vertex within it of the environment collides
margin: 2.0e-3        # m: the Cosserat baseline's fixed margin
max_body_step: 1.0e-3 # m: the body moves at most this between checked states
resolution_paths: 6   # motions per environment re-checked with twice the waypoints

outputs:
  metrics: ${paths.reports_dir}/risk.json   # the record (headline: reports/metrics/risk.json)
  dir: ${paths.reports_dir}/risk            # per-motion table and figures

# MLflow experiment <tracking.project>/risk (conf/tracking/default.yaml)
tracking:
  kind: risk
