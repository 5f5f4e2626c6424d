# tdcr-train-risk --help (template: conf/hydra/default.yaml)
app_name: tdcr-train-risk
header: |
  tdcr-train-risk: the whole-shape risk model (the effective tendon displacements behind each
  training capture, and a small MDN of their offsets): models/risk/actuation.pt,
  reports/risk_model.json and one MLflow run.

  Usage: tdcr-train-risk [group=option ...] [key=value ...]
    tdcr-train-risk                                  # data/default/train
    tdcr-train-risk data=paper actuation.n_components=6
    tdcr-train-risk split_path=data/lab/train robot=my_robot   # imported real captures
