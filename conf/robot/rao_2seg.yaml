# Two-segment benchmark robot of Rao, Peyron, Lilge and Burgner-Kahrs, "How to model
# tendon-driven continuum robots and benchmark modelling performance", Frontiers in Robotics
# and AI 7:630245 (2021), doi:10.3389/frobt.2020.630245, with the parameters of their
# published model (github.com/SvenLilge/tdcr-modeling, matlab/Parameters/tdcr_2segments.m;
# "[published]" below). SI units unless a key says otherwise.
# Schema: tdcr_mdn.robot.config.RobotSpec; validation: tdcr_mdn.robot.config.RobotConfig.
defaults:
  - schema
  - _self_

name: rao_2seg
description: >-
  Rao et al. 2021 two-segment TDCR: 2 x 0.2 m, 10 disks per segment, a 1.4 mm superelastic
  (NiTi) backbone, six straight tendons at 10 mm (three end at 0.2 m, three at the tip).

length: 0.4              # m [published]: two sections of 0.2 m
backbone_radius: 0.0007  # m [published]: solid rod, outer radius 1.4/2 mm
youngs_modulus: 54.0e9   # Pa [published]: E = 54 GPa (superelastic NiTi, austenite)
poisson_ratio: 0.3       # [published]: G = E / (2 (1 + nu)) = 20.8 GPa
density: 7470.0          # kg/m^3 [published as mass per length]: 0.0115 kg/m over the
                         # backbone's cross-section (1.54 mm^2); only acts when gravity is on

disks:                   # [published]: ten spacer disks per section, 20 mm apart (the last
                         # of each at its section's end), 0.2 g each
  per_segment:
    - {count: 10, spacing: 0.02}
    - {count: 10, spacing: 0.02}
  radius: 0.012          # m, ASSUMPTION: the model gives only the routing radius (10 mm);
                         # a disk must reach past its tendon holes, 12 mm leaves 2 mm of rim
  thickness: 0.003       # m, ASSUMPTION: 3 mm (not part of the model; mesh and cameras only)
  mass: 2.0e-4           # kg [published]: 0.2 g per disk

# Six straight tendons on a 10 mm routing circle [published], at 90, -30 and 210 degrees:
# tendons 0-2 end at the end of section 1 (s = 0.2 m) and bend it, tendons 3-5 run to the tip
# at the same angles (the model routes the two groups through the same channels; a real
# robot offsets them slightly, which the published model, and so this one, leaves out).
tendons:
  - {offset: 0.010, angle_deg: 90.0, end: 0.2}
  - {offset: 0.010, angle_deg: -30.0, end: 0.2}
  - {offset: 0.010, angle_deg: 210.0, end: 0.2}
  - {offset: 0.010, angle_deg: 90.0}
  - {offset: 0.010, angle_deg: -30.0}
  - {offset: 0.010, angle_deg: 210.0}

# Displacement limits, derived (not published): pulling one section-1 tendon by r theta bends
# section 1 by theta, and the published example load (8 N on one section-1 tendon) bends it
# by 90 degrees with a pull of 15.7 mm. +-16 mm spans about +-90 degrees per section; a
# tendon must be able to pay out about as much as its antagonist is pulled, so low = -high.
displacement_limits: [-0.016, 0.016]
# Tension limit, ASSUMPTION: 30 N, about 4x the published 8 N example load (a 0.3-0.4 mm
# braided steel or Dyneema tendon breaks at 100-200 N; 30 N leaves a safety factor of 3-6).
# The backbone is stiff in compression (EA = 83 kN): a displacement vector that pulls every
# tendon of a section needs the backbone to shorten, so such configurations need hundreds of N
# and are flagged (RodSolution.within_limits False) and dropped by the data protocol.
tension_limit: 30.0

base:                    # base frame in the world: backbone leaves the base along its +z
  position: [0.0, 0.0, 0.0]        # m
  rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
# m/s^2, world frame. The published benchmark runs without gravity (g = 0; the model keeps
# the disk and backbone weights for g = 9.81): `robot.gravity=[0,0,-9.81]` turns it on.
gravity: [0.0, 0.0, 0.0]

n_nodes: 21              # a node at every disk (20 mm apart), and so at the section end
solver:
  tolerance: 1.0e-9
  max_iterations: 200
  chunk_size: 0
  backend: compiled
mesh:
  circle_vertices: 16
  rings_per_segment: 2
