# B configurations x S points sampled from each cloud; val split by configuration.
_target_: tdcr_mdn.data.datamodule.CloudDataModule
data_dir: ${paths.data_dir}/${data.name}
batch_size: 32
points_per_config: 256
eval_points_per_config: 512
val_fraction: 0.1
seed: ${seed}
