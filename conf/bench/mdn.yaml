# tdcr-bench mdn: MDN latency/throughput (torch autograd, torch predict, fused numpy),
# measured fp32 matmul peak and the displacement-controlled Cosserat solve, same machine.
# Targets: single configuration <= 10 us on one core; batched >= 60 % of the matmul peak
# for the network's FLOPs; >= 100x faster per configuration than the Cosserat solve.
defaults:
  - /model@architecture: mdn

name: mdn
target: "tdcr_mdn.bench.mdn:run_benchmark"
# a checkpoint / network file / models:/ or runs:/ URI; null: the model selected by the
# last sweep (reports/sweep.json), else a randomly initialised network of `architecture`
model: null
threads: 1            # "on one core"
batches: [1, 64, 1024, 16384]
gemm_size: 1024
cosserat_batches: [1, 16]
cosserat_repeats: 2
min_seconds: 0.2      # per timing run
repeats: 5
seed: 0
chunk: 1024         # rows per block of the torch fused path (fits L2)
