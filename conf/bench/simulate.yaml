# tdcr-bench simulate: configurations/s and points/s of each data preset.
name: simulate
target: "tdcr_mdn.bench.sim:run_benchmark"
presets: [nano, default, paper]
# Presets timed on a fraction and extrapolated: the feasibility phase runs in full, the
# trial phase for `trial_shards` shards; the rest is scaled by the number of shards.
extrapolate: [paper]
trial_shards: 6
# torch intra-op threads while timing (as tdcr-simulate's default); null leaves torch's.
threads: 1
