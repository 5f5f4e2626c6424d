# tdcr-plan-study --help (template: conf/hydra/default.yaml)
app_name: tdcr-plan-study
header: |
  tdcr-plan-study: pool the planning study's environments (make plan-study runs tdcr-plan in
  each first) into reports/plan_study/<objective>.json, a figure and one MLflow run.

  Usage: tdcr-plan-study [key=value ...]
    tdcr-plan-study                                  # objective=p_robot, every environment
    tdcr-plan-study objective=point_bound envs=[cavity]
