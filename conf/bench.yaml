# tdcr-bench <target>: conf/bench/<target>.yaml names the benchmark function in its `run`
# block (`_target_`) with its knobs and the context it needs (e.g. `robot: ${robot}`).
defaults:
  - _self_
  - paths: default
  - tracking: default
  - hydra: default
  - robot: tdcr_4tendon
  - uncertainty: hysteresis
  - sensor: d405_pair
  - optional lab: ${robot}  # the robot's own lab set-up (conf/lab/<robot>.yaml)
  - bench: robot
  - override hydra/help: bench   # tdcr-bench --help

# compute threads (torch intra-op and BLAS) of every benchmark: each benchmark runs once
# per entry and every record says its count, so 1 and 2 threads sit side by side (the
# figures per core, and what a second core adds: the solver's, the MDN's and the bound's
# kernels are small, and on a busy 2-core machine two threads can spin-wait on each
# other). One number runs once; null = the libraries' default.
threads: [1, 2]

# side of the square fp32/fp64 matrix multiply timed on each thread count in every
# benchmark run (records `case: gemm_peak`): the hardware figure to judge the others by;
# 0 skips it
gemm_size: 1024

# MLflow experiment <tracking.project>/bench (conf/tracking/default.yaml)
tracking:
  kind: bench
