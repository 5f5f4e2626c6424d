# Reference robot: single-segment tendon-driven continuum robot with four tendons
# (the seed paper's / Utah lab's design). SI units unless a key says otherwise.
# Schema: tdcr_mdn.robot.config.RobotSpec; validation: tdcr_mdn.robot.config.RobotConfig.
defaults:
  - schema
  - _self_

name: tdcr_4tendon

length: 0.2              # m, backbone length
backbone_radius: 0.003   # m, solid circular backbone, radius 3 mm
youngs_modulus: 91.0e6   # Pa, effective modulus fitted to the reference robot (about 91 MPa;
                         # a fitted value, so it stays a parameter)
poisson_ratio: 0.3       # G = E / (2 (1 + nu)) = 35 MPa
density: 1100.0          # kg/m^3, ASSUMPTION: polymer / elastomer backbone (the soft fitted
                         # modulus points to one): rho A = 31 g/m, 6.2 g over the length,
                         # about as heavy as the nine disks together (6.3 g)

disks:                   # separator disks, rigidly fixed to the backbone
  count: 9               # nine disks, evenly spaced s_k = k L / 9 (the last at the tip)
  radius: 0.010          # m, about 10 mm
  thickness: 0.002       # m, ASSUMPTION: 2 mm thick printed disks
  mass: 7.0e-4           # kg, ASSUMPTION: PLA (1240 kg/m^3) annulus 10 mm / 3 mm radius,
                         # 2 mm thick = 0.71 g; applied as a point load at the disk centre

# Tendon i runs at offset (cos theta, sin theta, 0) in the backbone frame with
# theta(s) = angle + 2 pi turns s / L: offset 8 mm, three straight tendons 120 degrees
# apart and one helical tendon of about 1.5 turns over the length.
tendons:
  - {offset: 0.008, angle_deg: 0.0, turns: 0.0}
  - {offset: 0.008, angle_deg: 120.0, turns: 0.0}
  - {offset: 0.008, angle_deg: 240.0, turns: 0.0}
  # ASSUMPTION: the helix starts at 90 deg, so at every disk (60 deg per disk interval) it
  # sits between the straight tendons' holes; counter-clockwise about +z going distally.
  - {offset: 0.008, angle_deg: 90.0, turns: 1.5}

displacement_limits: [-0.010, 0.040]  # m per tendon, positive = pulled
tension_limit: 100.0     # N, ASSUMPTION: working load of a braided polymer tendon / actuator.
                         # Displacement solutions needing more are solved but flagged
                         # (RodSolution.within_limits False: ~18 % of the displacement box,
                         # where pulls on opposing tendons compress the backbone; the box
                         # corners need up to 172 N). Tension inputs above it are rejected;
                         # beyond ~50 N on one side the backbone bends tighter than the
                         # tendon offset and the solver may report non-convergence.

base:                    # base frame in the world: backbone leaves the base along its +z
  position: [0.0, 0.0, 0.0]        # m
  rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # ASSUMPTION: pointing up
gravity: [0.0, 0.0, -9.81]         # m/s^2, world frame

n_nodes: 10              # arc-length nodes: one segment per disk interval. The 4th-order scheme
                         # (two Gauss points and a Magnus step per segment) then puts the tip
                         # within 2 um (median) / 0.2 mm (99th percentile) of the converged
                         # shape over the displacement range, at twice the speed of 19 nodes
                         # (0.1 um / 12 um) and four times that of 37 (0.006 um / 0.7 um)
solver:
  tolerance: 1.0e-9      # dimensionless residual below which a configuration is converged
  max_iterations: 200    # Newton iterations / relaxation sweeps (typically 5-8 / 7-9)
  chunk_size: 0          # configurations per chunk of the torch backend (0 = automatic)
  backend: compiled      # compiled: per-configuration kernels (numba), configurations in
                         # parallel; torch: batched tensor operations (the reference)
mesh:                    # body mesh (backbone tube + disks) handed to the cameras / planner
  circle_vertices: 16    # vertices per cross-section circle
  rings_per_segment: 4   # tube rings per solver segment (sub-rings placed on the solved shape)
