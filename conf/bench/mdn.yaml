# tdcr-bench mdn: MDN latency/throughput (torch autograd, the public predict, fused numpy and torch),
# measured fp32 matmul peak and the displacement-controlled Cosserat solve, same machine,
# on `threads` (conf/bench.yaml: 1, "on one core").
# Targets: single configuration <= 10 us on one core; batched >= 60 % of the matmul peak
# for the network's FLOPs; >= 100x faster per configuration than the Cosserat solve.
defaults:
  - /model@run.architecture: mdn
  - /schema/checkpoint@run.checkpoint
  - _self_

name: mdn
run:
  _target_: tdcr_mdn.bench.mdn.run_benchmark
  _recursive_: false   # `architecture` (the MDN module's config) is read, not built
  _convert_: all
  robot: ${robot}
  # which model: checkpoint.uri (a network file, models:/ or runs:/ URI) or checkpoint.k
  # of the sweep below (null: its selected model); without a sweep, a randomly
  # initialised network of `architecture`
  checkpoint:
    uri: null
    k: null
    sweep: n_components   # reports/sweeps/n_components.json: the pipeline's K sweep
  sweeps_dir: ${paths.sweeps_dir}   # the summary read: <sweeps_dir>/<checkpoint.sweep>.json
  client: null        # the MLflow client of tdcr-bench's tracker (the command line sets it)
  batches: [1, 64, 1024, 16384]
  gemm_size: 1024
  cosserat_batches: [1, 16]
  cosserat_repeats: 2
  min_seconds: 0.2    # per timing run
  repeats: 5
  seed: 0
  chunk: 1024         # rows per block of the torch fused path (fits L2)
