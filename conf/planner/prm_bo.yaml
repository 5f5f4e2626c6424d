# Nominal trajectory (OMPL PRM in tendon-displacement space) and its optimisation (one
# waypoint per iteration: Bayesian optimisation of the collision bound, or the random-search
# baseline). Both are partial functions: tdcr-plan supplies the task, the limits, the
# validity rule and the bound; the optimizer's seed is the base seed (task i uses seed + i).
validity:
  clearance: 0.010     # m, every component mean keeps this from the surface (disk radius)
  resolution: 0.001    # m of displacement between configurations checked along a motion
prm:
  _target_: tdcr_mdn.planning.plan_prm
  _partial_: true
  planner: PRM         # or PRMstar
  time_limit: 10.0     # s
  seed: 1
  simplify: false
  n_waypoints: 20      # the optimised trajectory has at least this many waypoints
optimizer:
  _target_: tdcr_mdn.planning.optimize_trajectory
  _partial_: true
  method: bo           # the baseline runs the same with method=random
  n_iterations: 50
  n_candidates: 256
  radius: 0.004        # m of displacement around the picked waypoint
  refit_every: 5
  seed: 0
