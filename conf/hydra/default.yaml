# Hydra's own logs go under outputs/; results go to ${paths.*}.
run:
  dir: ${paths.root_dir}/outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root_dir}/multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
# `<app> --help`: the app's usage (conf/hydra/help/<app>.yaml: app_name, header, which each
# primary config picks with `override hydra/help: <app>`), then only the config groups that
# app composes (tdcr_mdn.cli.config_groups_help), then its config.
help:
  footer: |
    Hydra's own flags and groups (launchers, sweepers, logging): ${hydra.help.app_name} --hydra-help
    Tab completion in bash: eval "$$(${hydra.help.app_name} -sc install=bash)"
  template: |
    ${hydra.help.header}
    == Config groups ==
    Choose an option of a group with group=option (* marks the current choice):

    ${tdcr_config_groups:}
    == Config ==
    Override anything in the config (key=value; ${hydra.help.app_name} --cfg job prints it,
    --cfg job --resolve with the values filled in):

    $CONFIG
    ${hydra.help.footer}
