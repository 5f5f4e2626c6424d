# Hydra's own logs go under outputs/; results go to ${paths.*}.
run:
  dir: ${paths.root_dir}/outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root_dir}/multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
