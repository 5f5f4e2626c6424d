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
  # Tensions are drawn uniformly in [0, max_tension] N per tendon (null: the robot's
  # tension_limit). Above ~50 N on one side the reference backbone would bend tighter than
  # the tendon offset, where the rod model stops being meaningful. Displacements are drawn
  # uniformly within the robot's displacement limits.
  max_tension: 50.0
