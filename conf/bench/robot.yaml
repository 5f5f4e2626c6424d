# tdcr-bench robot: shapes per second of the Cosserat solver (robot: conf/robot/).
name: robot
run:
  _target_: tdcr_mdn.bench.robot.run_benchmark
  _convert_: all
  robot: ${robot}
  batch_sizes: [1, 100, 10000]
  cases: [tension_noload, tension_gravity, displacement_gravity]
  repeats: 3              # timed runs per case and batch; the fastest counts
  seed: 0
  # Tensions are drawn uniformly in [0, max_tension] N per tendon (null: tension_fraction
  # times the robot's tension_limit, so the benchmark fits any robot: 50 N for the reference
  # robot's 100 N, 15 N for rao_2seg's 30 N). Above ~50 N on one side the reference backbone
  # would bend tighter than the tendon offset, where the rod model stops being meaningful;
  # rao_2seg's 15 N bends a segment about 170 degrees. Displacements are drawn uniformly
  # within the robot's displacement limits.
  max_tension: null
  tension_fraction: 0.5
