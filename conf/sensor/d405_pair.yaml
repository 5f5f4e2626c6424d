# Two RealSense D405-like depth cameras on opposite sides of the robot (tdcr_mdn.sim.sensor).
# Base frame: the robot's base at the origin, backbone along +z (0.2 m long); bent shapes
# reach about +-0.15 m sideways and 0.05 m below the base. Each camera is 0.4 m from the
# axis with its 87 deg axis horizontal, so even the nearest part of a strongly bent robot
# (0.25 m away) is in view: +-0.24 m sideways, z in about [-0.05, 0.23] m.
# Lengths in metres, angles in degrees, sizes in pixels.
defaults:
  - schema
  - _self_

cameras:
  - name: left
    position: [0.4, 0.0, 0.09]
    look_at: [0.0, 0.0, 0.09]
    up: [0.0, 0.0, 1.0]   # world +z appears upwards in the image
    width: 424            # a D405 depth mode (424x240): pixel pitch 1.8 mm at 0.4 m
    height: 240
    fov_deg: [87.0, 58.0]
    intrinsics: []        # [fx, fy, cx, cy] px to override fov_deg
    min_range: 0.07       # D405: ideal range 0.07-0.5 m; depth is returned (noisier) beyond
    max_range: 0.6
  - name: right
    position: [-0.4, 0.0, 0.09]
    look_at: [0.0, 0.0, 0.09]
    up: [0.0, 0.0, 1.0]
    width: 424
    height: 240
    fov_deg: [87.0, 58.0]
    intrinsics: []
    min_range: 0.07
    max_range: 0.6
noise_k: 0.008              # 1/m: sigma(z) = k z^2 -> 0.7 mm at 0.3 m, 1.3 mm at 0.4 m, 2 mm at 0.5 m
flying_pixel_prob: 0.05     # share of depth-edge pixels that fly towards the background
flying_pixel_edge: 0.01     # m: depth jump to a neighbour that makes an edge
flying_pixel_max_jump: 0.03 # m: farthest a flying pixel moves
crop_min: [-0.25, -0.25, -0.1]  # m: workspace box (base frame) kept by the clean-up
crop_max: [0.25, 0.25, 0.25]
voxel_size: 0.0025          # m: voxel down-sampling edge (about 700-1,000 points per capture)
outlier_neighbors: 16       # statistical outlier removal: neighbours...
outlier_std_ratio: 2.5      # ...and the std multiple beyond which a point is dropped
