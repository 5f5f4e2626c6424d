# tdcr-risk --help (template: conf/hydra/default.yaml)
app_name: tdcr-risk
header: |
  tdcr-risk: is the robot's collision probability P_robot calibrated? Near-contact motions in
  each environment, the whole-shape risk model against the simulated robot, with the point
  bound and the noise-free Cosserat body as baselines: reports/risk.json, reports/risk/.

  Usage: tdcr-risk [group=option ...] [key=value ...]
    tdcr-risk                                        # cavity + obstacle (make run's set)
    tdcr-risk environments=[cavity,obstacle,collapse,effusion] motions.n_paths=125 n_rollouts=200
