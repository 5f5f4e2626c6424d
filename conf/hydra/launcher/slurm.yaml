# hydra/launcher=slurm : every job of a multirun becomes one SLURM job, through submitit
# (pip install -e '.[cluster]'). The parent run is opened and summarised on the submitting
# host: use shared paths (paths.root_dir) and a tracking server (MLFLOW_TRACKING_URI).
#   tdcr-train -m sweep=n_components hydra/launcher=slurm hydra.launcher.partition=gpu \
#       hydra.launcher.gpus_per_node=1 hydra.launcher.timeout_min=120 trainer=gpu
# Other submitit_slurm settings: account, qos, constraint, mem_gb, cpus_per_task, setup
# (shell lines run before each job, e.g. ["module load cuda"]), additional_parameters.
defaults:
  - submitit_slurm

partition: null        # the cluster's default partition unless given
timeout_min: 60        # SLURM stops a job after this; running the command again resumes it
cpus_per_task: 4       # data loading and the evaluation; torch uses `threads` of them
gpus_per_node: null    # e.g. 1 with trainer=gpu
tasks_per_node: 1      # Lightning DDP: = trainer.devices (with trainer=ddp)
nodes: 1               # Lightning DDP over nodes: = trainer.num_nodes
mem_gb: 16
max_num_timeout: 2     # requeue a job that hit timeout_min this many times
