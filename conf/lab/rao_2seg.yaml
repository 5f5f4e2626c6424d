# @package _global_
# The lab set-up of the 0.4 m two-segment robot (conf/robot/rao_2seg.yaml): its camera rig
# and its tendons' friction, merged over the chosen sensor and uncertainty. Every command
# that composes those lists `optional lab: ${robot}` (simulate.yaml, bench.yaml,
# import.yaml), so `robot=<name>` picks conf/lab/<name>.yaml when it exists (the reference
# robot has none and keeps d405_pair and hysteresis as they are); `lab=<other>` picks
# another, `~lab` none.
#
# Camera framing. Bent, this robot reaches 0.34 m sideways and spans z in [0, 0.4] m
# (measured over its displacement box), twice the reference robot's reach: the reference
# rig (D405s 0.4 m from the axis, range 0.07-0.5 m) would sit inside its workspace. Two
# D435-like cameras (87 x 58 deg, 848 x 480) 0.8 m from the axis at half height: the nearest
# point of a robot bent towards a camera is 0.46 m away, where the 58 deg vertical view
# spans 0.51 m, and the farthest 1.14 m. Pixel pitch 1.8 mm at 0.8 m, the reference rig's at
# 0.4 m. Lengths in metres, angles in degrees, sizes in pixels.
sensor:
  cameras:
    - name: left
      position: [0.8, 0.0, 0.2]
      look_at: [0.0, 0.0, 0.2]
      up: [0.0, 0.0, 1.0]
      width: 848
      height: 480
      fov_deg: [87.0, 58.0]
      intrinsics: []
      min_range: 0.28       # D435 minimum depth at 848 x 480
      max_range: 1.5
    - name: right
      position: [-0.8, 0.0, 0.2]
      look_at: [0.0, 0.0, 0.2]
      up: [0.0, 0.0, 1.0]
      width: 848
      height: 480
      fov_deg: [87.0, 58.0]
      intrinsics: []
      min_range: 0.28
      max_range: 1.5
  # Intel's stereo RMS error z^2 s / (f b): subpixel s = 0.08, f = 447 px (848 px over 87 deg),
  # baseline b = 50 mm -> 0.0036 / m: 0.8 mm at 0.46 m, 2.3 mm at 0.8 m, 4.7 mm at 1.14 m
  noise_k: 0.0036
  crop_min: [-0.4, -0.4, -0.05]  # m: the reach (0.34 m) plus a margin; the base plate at z = 0
  crop_max: [0.4, 0.4, 0.45]
  voxel_size: 0.0035    # m: about 1,000 points per capture, as the reference rig keeps (2.5 mm
                        # voxels gave 2,000 on this robot's larger body)

# Friction play per tendon (conf/uncertainty/hysteresis.yaml's play bands times this factor),
# ASSUMPTION: the play grows with the friction sites a tendon passes: the section-1 tendons
# pass 10 disks (as the reference robot's straight tendons: 1.0), the tip tendons 20 (2.0).
uncertainty:
  tendon_scale: [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
