# Lightning DDP: one process per device (under SLURM/submitit, one task per device).
defaults:
  - cpu

strategy: ddp
accelerator: auto
devices: 2
num_nodes: 1
