# tdcr-train-risk: the whole-shape risk model (tdcr_mdn.planning.RiskModel). Every capture of
# the training split gets the effective tendon displacements whose Cosserat body best
# explains its cloud; a small MDN learns their offsets from the commanded displacements.
#   tdcr-train-risk                          # data/default/train -> models/risk/actuation.pt
#   tdcr-train-risk data=paper actuation.n_components=6
#   tdcr-train-risk split_path=data/lab/train robot=my_robot   # imported real captures
defaults:
  - /schema/fit@fit
  - /schema/actuation@actuation
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - robot: tdcr_4tendon
  - data: default
  - override hydra/help: train_risk   # tdcr-train-risk --help

seed: 0
# torch and BLAS threads: the rod solves are batched but small; 1 is fastest on a busy machine
threads: 1
split_path: null      # the training split (null: <paths.data_dir>/<data.name>/train)

fit:                  # tdcr_mdn.training.risk.ActuationFitSettings
  max_points: 512     # points per capture (seeded subsample of ~860)
  iterations: 15
  robust_scale: 2.0e-3
  max_residual: 3.0e-3
  noise_captures: 256 # captures refitted as two halves: the fit's own error (0: not measured)

actuation:            # tdcr_mdn.training.risk.ActuationTrainSettings
  n_components: 4
  width: 64
  depth: 2
  memory_widths: [2.5e-4, 5.0e-4, 1.0e-3]  # m: the motion memory of each ensemble member
  lr: 1.0e-2          # full-batch AdamW; the best validation epoch is kept
  bootstrap: false    # true: each member on a resample of the configurations
  deconvolve: true    # the likelihood adds the fit's measured error, samples leave it out
  val_fraction: 0.15  # configurations held out: early stopping and the model's error

registry:
  enabled: true
  name: tdcr-risk
outputs:
  model: ${paths.models_dir}/risk/actuation.pt      # what RiskModel.load() reads by default
  fits: ${paths.models_dir}/risk/fitted_captures.npz
  summary: ${paths.reports_dir}/risk_model.json     # the record (headline: metrics/ beside it)
  figure: ${paths.reports_dir}/figures/risk/offsets.png

# MLflow experiment <tracking.project>/risk (conf/tracking/default.yaml)
tracking:
  kind: risk
