# Output folders of the two-segment robot (conf/robot/rao_2seg.yaml): its data sets, models
# and reports live under names of their own, beside the reference robot's, so neither
# replaces the other's (`paths=rao_2seg` on every command of its pipeline,
# studies/rao_2seg/dvc.yaml). The cache is shared: its entries are keyed by their content.
defaults:
  - default
  - _self_

data_dir: ${paths.root_dir}/data/rao_2seg
models_dir: ${paths.root_dir}/models/rao_2seg
reports_dir: ${paths.root_dir}/reports/rao_2seg
