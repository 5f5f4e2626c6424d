# tdcr-plan: plan (PRM under the robot's validity rule), lower the robot's collision
# probability P_robot along the motion (default; planner.search.objective=point_bound: the
# paper's mode) with BO and the baselines, and score every trajectory with both quantities:
# the point bound (the paper's bound on the probability that a point drawn from a waypoint's
# predicted mixture lies outside free space; not the robot's collision probability) and
# P_robot, validated by Monte Carlo (point bound) and the simulated robot (P_robot).
#   tdcr-plan                                        # the sweep's selected model, env=cavity
#   tdcr-plan env=collapse tasks.n_tasks=20          # a real chest mesh (../shared/data)
#   tdcr-plan planner.search.objective=point_bound   # paper mode: BO lowers the point bound
#   tdcr-plan env=mesh env.path=my.stl env.scale=0.001 checkpoint.uri=models:/tdcr-mdn/3
#   tdcr-plan checkpoint.k=5                         # the sweep's model with K = 5
#   tdcr-plan tasks.file=tasks.json                  # your own tasks (JSON or CSV)
#   make plan-study                                  # the README's study (3 meshes, 5 seeds)
defaults:
  - /schema/checkpoint@checkpoint
  - /schema/validation@validation
  - /schema/tasks@tasks
  - /schema/figures@figures
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - robot: tdcr_4tendon
  - uncertainty: hysteresis
  - optional lab: ${robot}  # the robot's own lab set-up (conf/lab/<robot>.yaml)
  - env: cavity
  - planner: prm_bo
  - override hydra/help: plan   # tdcr-plan --help

# torch intra-op threads (rod solver, MDN, GP): 1, because every tensor here is small and
# extra threads on a busy machine spin-wait (measured: rollouts 3x, BO 4x slower with 2)
threads: 1

checkpoint:           # which trained MDN (tdcr_mdn.config.CheckpointConfig)
  uri: null           # checkpoint (.pt/.ckpt) or MLflow URI (models:/tdcr-mdn/3, runs:/...);
                      # null: a model of the sweep `sweep`
  k: null             # with uri null: the sweep's model with k components (null: the selected)
  registry: tdcr-mdn  # registered model whose latest version is used without a sweep summary
  sweep: n_components # the sweep read: ${paths.sweeps_dir}/<sweep>.json
fast_predictor: true  # fused numpy forward pass (tdcr_mdn.models.fast) for the many small queries
risk_model: ${paths.models_dir}/risk/actuation.pt  # the whole-shape risk model (tdcr-train-risk):
                      # a file or an MLflow URI (models:/tdcr-risk/1)

tasks:               # tdcr_mdn.planning.tasks.TaskSetConfig (schema/tasks)
  file: null         # JSON or CSV task file (tdcr_mdn.planning.tasks); null: generate
  n_tasks: 6         # generated tasks (start and goal pass the endpoint rule, the straight line
                     # is not valid); 6 keep `make run` in budget; the study uses 20
  seed: 0
  min_separation: 0.01     # m of displacement between start and goal

validation:          # tdcr_mdn.planning.validation.ValidationSettings (schema/validation)
  mc_samples: 10000        # plain Monte Carlo points per waypoint (exact binomial tests)
  mc_alpha: 0.05           # level of each one-sided test of the point bound (per waypoint:
                           # Clopper-Pearson at 1 - 2 alpha; pooled: exact binomial sum)
  importance_samples: 10000  # importance-sampling points per waypoint below importance_below
                             # (z tests, per waypoint and pooled; 0: none)
  importance_below: 1.0e-3   # point bounds below this are importance-sampled
  importance_scale: 2.5      # proposal: each component widened this many times ...
  importance_defensive: 0.2  # ... mixed with this share of the component itself
  n_rollouts: 50           # simulated-robot rollouts per trajectory, along the whole motion
  rollout_trajectories: [initial, bo]   # of initial, bo, random, exhaustive (seed 0)
  path_step: 1.0e-4        # m, commanded-path sampling for the hysteresis
  body_clearance: 0.0      # m, margin of the body from the surface (rollouts and P_robot)
  risk_samples: 1000       # risk-model realisations per trajectory's reported P_robot
  max_body_step: 1.0e-3    # m, the body moves at most this between checked states
  seed: 0

figures:             # tdcr_mdn.planning.figures.FigureSettings (schema/figures)
  enabled: true
  n_std: 2.0               # ellipsoid size, standard deviations
  plotlyjs: directory      # plotly.js: directory (offline, one plotly.min.js beside), true, cdn

outputs:
  metrics: ${paths.reports_dir}/plan.json        # the record (headline: metrics/plan.json)
  dir: ${paths.reports_dir}/plan                 # figures, tasks.json, per-task records
  cache: ${paths.cache_dir}/plan                 # finished tasks (a re-run skips them)
force: false               # recompute finished tasks

# MLflow experiment <tracking.project>/plan (conf/tracking/default.yaml)
tracking:
  kind: plan
