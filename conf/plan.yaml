# tdcr-plan: plan (PRM), compute the point bounds (the paper's bound on the probability that
# a point drawn from a waypoint's predicted mixture lies outside free space; not the robot's
# collision probability), lower them (BO and the random baseline) and validate (Monte Carlo
# tests of the point bound, simulated robot) every task of a task set in one environment.
#   tdcr-plan                                        # the sweep's selected model, env=cavity
#   tdcr-plan env=collapse tasks.n_tasks=20          # a real chest mesh (../shared/data)
#   tdcr-plan env=mesh env.path=my.stl env.scale=0.001 checkpoint.uri=models:/tdcr-mdn/3
#   tdcr-plan checkpoint.k=5                         # the sweep's model with K = 5
#   tdcr-plan tasks.file=tasks.json                  # your own tasks (JSON or CSV)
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
  - env: cavity
  - planner: prm_bo

# torch intra-op threads (rod solver, MDN, GP): 1, because every tensor here is small and
# extra threads on a busy machine spin-wait (measured: rollouts 3x, BO 4x slower with 2)
threads: 1

checkpoint:           # which trained MDN (tdcr_mdn.config.CheckpointConfig)
  uri: null           # checkpoint (.pt/.ckpt) or MLflow URI (models:/tdcr-mdn/3, runs:/...);
                      # null: a model of the sweep summary (paths.sweep_summary)
  k: null             # with uri null: the sweep's model with k components (null: the selected)
  registry: tdcr-mdn  # registered model whose latest version is used without a sweep summary
fast_predictor: true  # fused numpy forward pass (tdcr_mdn.models.fast) for the many small queries

tasks:               # tdcr_mdn.planning.tasks.TaskSetConfig (schema/tasks)
  file: null         # JSON or CSV task file (tdcr_mdn.planning.tasks); null: generate
  n_tasks: 6         # generated tasks (start and goal valid, straight line not); 6 keep `make
                     # run` within ~4 min on 2 cores; the study uses tasks.n_tasks=20
  seed: 0
  min_separation: 0.01     # m of displacement between start and goal
  require_feasible: true   # start and goal reachable by the robot within its tension limit
  require_free_body: true  # the robot's nominal body mesh (no hysteresis) is free at start and goal

validation:          # tdcr_mdn.planning.validation.ValidationSettings (schema/validation)
  mc_samples: 10000        # plain Monte Carlo points per waypoint (exact binomial tests)
  mc_alpha: 0.05           # level of each one-sided test of the point bound (per waypoint:
                           # Clopper-Pearson at 1 - 2 alpha; pooled: exact binomial sum)
  importance_samples: 10000  # importance-sampling points per waypoint below importance_below
                             # (z tests, per waypoint and pooled; 0: none)
  importance_below: 1.0e-3   # point bounds below this are importance-sampled
  importance_scale: 2.5      # proposal: each component widened this many times ...
  importance_defensive: 0.2  # ... mixed with this share of the component itself
  n_rollouts: 50           # simulated-robot rollouts per trajectory
  rollout_trajectories: [initial, bo]
  path_step: 1.0e-4        # m, commanded-path sampling for the hysteresis
  body_clearance: 0.0      # m, margin of the body mesh from the surface
  seed: 0

figures:             # tdcr_mdn.planning.figures.FigureSettings (schema/figures)
  enabled: true
  n_std: 2.0               # ellipsoid size, standard deviations
  plotlyjs: cdn            # plotly.js in the HTML files: cdn (small files) or true (offline)

outputs:
  metrics: ${paths.reports_dir}/plan.json        # DVC metrics
  dir: ${paths.reports_dir}/plan                 # figures, tasks.json, per-task records
  cache: ${paths.cache_dir}/plan                 # finished tasks (a re-run skips them)
force: false               # recompute finished tasks
