# tdcr-plan-study: pool the planning study's environments (make plan-study runs tdcr-plan in
# each first). Reads ${study_dir}/<objective>/<env>/tasks/*.json; a running study can be
# read: the report counts the finished tasks.
#   tdcr-plan-study objective=point_bound envs=[cavity]
defaults:
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - override hydra/help: plan_study   # tdcr-plan-study --help

objective: p_robot           # the study's objective (p_robot or point_bound)
envs: [cavity, collapse, effusion]
study_dir: ${paths.reports_dir}/plan_study
outputs:
  metrics: ${study_dir}/${objective}.json
  figure: ${study_dir}/${objective}.png

# MLflow experiment <tracking.project>/plan (conf/tracking/default.yaml)
tracking:
  kind: plan
