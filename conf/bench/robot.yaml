# tdcr-bench robot: shapes per second of the Cosserat solver (robot: conf/robot/).
name: robot
target: "tdcr_mdn.bench.robot:run_benchmark"
batch_sizes: [1, 100, 10000]
cases: [tension_noload, tension_gravity, displacement_gravity]
repeats: 3              # timed runs per case and batch; the fastest counts
seed: 0
# Tensions are drawn uniformly in [0, max_tension] N per tendon (null: the robot's
# tension_limit). Above ~50 N on one side the reference backbone would bend tighter than
# the tendon offset, where the rod model stops being meaningful. Displacements are drawn
# uniformly within the robot's displacement limits.
max_tension: 50.0
# torch intra-op threads while timing (null: as set by tdcr-bench `threads`). The solver's
# per-chunk tensors are small; on a shared 2-core machine two OpenMP threads spin-wait on
# each other and run many times slower than one.
threads: 1
