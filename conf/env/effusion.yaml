# Pleural-effusion region (Kuntz-Lab/Tendon_Robot_Learning, BSD-3), read from
# ../shared/data (not copied into the project). 24,813 triangles in 43 pieces, not
# watertight (insertion hole of radius ~9 mm at (0.6, 0.2, 3.4) mm, small gaps between
# pieces), so free space is the "soup" rule: the robot must not cross a surface.
#
# The 0.2 m robot's straight home shape does not fit the mesh as it is (the longest
# straight free segment from the hole is ~0.10 m). So: the base sits at the hole's
# centre, the insertion direction is tilted 60 degrees from +z towards -x/-y (the
# longest free segment through the hole that keeps its distance from the walls), and the
# mesh is scaled x2.75 about the insertion point. Then the straight home shape (0..0.2 m
# along the base's +z) lies in free space with >= 10 mm clearance beyond 2 cm from the
# base, and the first surface ahead is 0.27 m away (checked in
# tests/planning/test_environment.py).
_target_: tdcr_mdn.planning.load_environment
name: effusion
path: ${paths.root_dir}/../shared/data/effusion-region-6k-with-hole.stl
scale: 2.75
free_space: soup
base_pose:
  position: [0.0006, 0.0002, 0.0034]
  direction: [-0.58, -0.64, 0.50]
  roll: 0.0
