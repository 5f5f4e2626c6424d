# tdcr-bench plan: the planner's figures (tdcr_mdn.bench.plan, tdcr_mdn.bench.tasks)
#   point_bound: time of the point bound (the bound on the probability that a point drawn
#                from the mixture lies outside free space) per configuration, on synthetic
#                body-shaped mixtures of K components;
#   robot_risk:  time of P_robot (the robot's collision probability along the motion) of a
#                planned 20-waypoint trajectory with 1,000 realisations;
#   task:        planning one task: the lazy PRM, then 50 BO iterations per objective.
# robot_risk and task use the trained models of `make run` (skipped without them).
# Environments whose mesh file is absent (../shared/data) are reported as skipped.
#   tdcr-bench plan 'bench.run.cases=[point_bound]'    # the bound alone (no models needed)
defaults:
  - /env@run.envs.cavity: cavity
  - /env@run.envs.collapse: collapse
  - /env@run.envs.effusion: effusion
  - /planner@run.tasks.planner: prm_bo
  - /schema/checkpoint@run.tasks.checkpoint
  - _self_

name: plan
run:
  _target_: tdcr_mdn.bench.plan.run_benchmark
  _recursive_: false   # the environments are built one by one inside (absent meshes skip)
  _convert_: all
  n_configs: 256
  n_components: [1, 5, 10]
  repeats: 3
  seed: 0
  sigma_along: 0.012   # m, component spread along the body
  sigma_across: 0.002  # m, across it
  cases: [point_bound, robot_risk, task]
  client: null         # the MLflow client (set by tdcr-bench)
  tasks:               # tdcr_mdn.bench.tasks.run_task_benchmark
    robot: ${robot}
    sweeps_dir: ${paths.sweeps_dir}
    risk_model: ${paths.models_dir}/risk/actuation.pt
    checkpoint:        # which trained MDN (as tdcr-plan's checkpoint block)
      uri: null
      k: null
      registry: tdcr-mdn
      sweep: n_components
    n_tasks: 5         # generated tasks per environment (as tdcr-plan generates them)
    seed: 0
    risk_samples: 1000 # realisations of the timed P_robot
    repeats: 3         # timed P_robot runs (the fastest counts)
    bo_iterations: 50  # BO iterations per task and objective (no evaluation budget)
    objectives: [p_robot, point_bound]
