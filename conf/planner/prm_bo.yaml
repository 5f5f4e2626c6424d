# Nominal trajectory (OMPL PRM in tendon-displacement space) and its optimisation (one
# waypoint per iteration: Bayesian optimisation of P_robot, the robot's collision probability
# along the motion, or in paper mode of the paper's point bound; the baselines random local
# search and exhaustive candidate evaluation). prm and optimizer are partial functions:
# tdcr-plan supplies the task, the limits, the validity rule and the objective; the
# optimizer's seed is the base seed (task i, seed s use seed + i + 10007 s).
validity:              # tdcr_mdn.planning.validity.RobotValidity.from_settings
  clearance: 0.001     # m, the nominal body's least distance from the surface along motions
  endpoint_clearance: 0.003  # m, at a start or goal (and at least the hysteresis spread there)
  spread_quantile: 0.99      # the spread: this quantile of the body's largest deviation
  max_body_step: 0.001 # m, the nominal body moves at most this between checked states
  coarse_step: 0.002   # m of displacement, a motion's quick first check
  support_quantile: 0.95     # training support: within this quantile of the captures'
  support_scale: 1.0         # nearest-neighbour spacing (times scale) of a training config
  mixture_clearance: 0.010   # m, the paper's rule: every component mean this far from the
                             # surface (null: off)
  mixture_resolution: 0.001  # m of displacement between the mixture rule's checks
search:                # tdcr_mdn.planning.search.SearchSettings
  objective: p_robot   # p_robot (default) or point_bound (paper mode)
  methods: [bo, random, exhaustive]
  seeds: 1             # optimiser seeds per task (the study: 5)
  risk_samples: 256    # realisations per P_robot evaluation (common random numbers)
  risk_clearance: 0.0  # m
  max_body_step: 0.001 # m
  exhaustive_candidates: {point_bound: null, p_robot: 4}  # per iteration (null: all)
  max_evaluations: {point_bound: null, p_robot: 20}  # every method's budget (null: the
                       # iterations alone; the point bound costs ms, P_robot about 1 s)
  solvability_time_limit: 60.0  # s, long-budget PRM on tasks the planner did not solve
prm:
  _target_: tdcr_mdn.planning.plan_prm
  _partial_: true
  planner: LazyPRM     # checks only the motions on candidate paths, one roadmap per environment
                       # (tdcr_mdn.planning.lazy_prm; reproducible); or OMPL's PRM / PRMstar
  time_limit: 60.0     # s, a guard: the lazy PRM's answer does not depend on it
  seed: 1
  simplify: false      # OMPL's path simplifier (PRM / PRMstar only)
  n_waypoints: 20      # the optimised trajectory has at least this many waypoints
  max_neighbors: 10    # roadmap neighbours per milestone
  n_milestones: 64     # the lazy PRM's first roadmap (valid milestones), doubled while no path ...
  max_milestones: 1024 # ... up to this (the solvability run: no limit, solvability_time_limit)
optimizer:
  _target_: tdcr_mdn.planning.optimize_trajectory
  _partial_: true
  n_iterations: 20
  n_candidates: 256
  radius: 0.004        # m of displacement around the picked waypoint
  refit_every: 5
  seed: 0
