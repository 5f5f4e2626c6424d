# tdcr-simulate --help (template: conf/hydra/default.yaml)
app_name: tdcr-simulate
header: |
  tdcr-simulate: the simulated lab (hysteresis, depth cameras, the data-collection protocol)
  writes the data set <paths.data_dir>/<data.name>/{train,test} and one MLflow run; finished
  work is kept, so a stopped run resumes.

  Usage: tdcr-simulate [group=option ...] [key=value ...]
    tdcr-simulate                                    # data=default: data/default/
    tdcr-simulate data=nano                          # seconds: data/nano/
    tdcr-simulate data=paper uncertainty=none paths.data_dir=/some/dir
    tdcr-simulate robot=rao_2seg paths=rao_2seg      # the two-segment robot: data/rao_2seg/default/
