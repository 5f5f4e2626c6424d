# tdcr-plan --help (template: conf/hydra/default.yaml)
app_name: tdcr-plan
header: |
  tdcr-plan: plan in one environment (PRM under the robot's validity rule), lower the robot's
  collision probability P_robot (or, planner.search.objective=point_bound, the paper's point
  bound) with BO and the baselines, and validate every trajectory: reports/plan.json,
  reports/plan/ and an MLflow parent run with a child per task.

  Usage: tdcr-plan [group=option ...] [key=value ...]
    tdcr-plan                                        # the K sweep's selected model, env=cavity
    tdcr-plan env=collapse tasks.n_tasks=20          # a real chest mesh (../shared/data)
    tdcr-plan planner.search.objective=point_bound   # paper mode
    tdcr-plan env=mesh env.path=my.stl env.scale=0.001 checkpoint.uri=models:/tdcr-mdn/3
    tdcr-plan checkpoint.k=5 checkpoint.sweep=n_components   # the sweep's model with K = 5
    tdcr-plan tasks.file=tasks.json                  # your own tasks (JSON or CSV)
