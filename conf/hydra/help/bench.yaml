# tdcr-bench --help (template: conf/hydra/default.yaml)
app_name: tdcr-bench
header: |
  tdcr-bench: run one benchmark (conf/bench/<target>.yaml), print a table, write
  reports/bench/<target>.json and log one MLflow run.

  Usage: tdcr-bench <target> [key=value ...]    (short for tdcr-bench bench=<target> ...)
    tdcr-bench robot                                 # the Cosserat solver
    tdcr-bench simulate                              # the simulated lab
    tdcr-bench mdn                                   # the MDN against the matmul peak
    tdcr-bench mdn bench.run.checkpoint.sweep=smoke  # ... of another sweep's model
    tdcr-bench plan 'bench.run.cases=[point_bound]'  # the planner's figures
