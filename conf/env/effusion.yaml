# Pleural-effusion region (Kuntz-Lab/Tendon_Robot_Learning, BSD-3), read from
# ../shared/data (not copied into the project). 24,813 triangles in 43 pieces, not
# watertight (insertion hole of radius ~9 mm at (0.6, 0.2, 3.4) mm, small gaps between
# pieces), so free space is the "soup" rule: the robot must not cross a surface.
#
# The 0.2 m robot's straight home shape does not fit the mesh as it is (the longest
# straight free segment through the hole is ~0.06 m along +z). So: the base sits at the
# hole's centre, the insertion direction is tilted 15 degrees from +z (towards -x: the
# straight line through the hole that stays farthest from the walls), and the mesh is
# scaled x2.75 about the insertion point. Then the straight home shape (0..0.2 m along the
# base's +z) lies in free space with >= 22 mm clearance everywhere (the disks' radius is
# 10 mm) and the first surface ahead of the base is 0.24 m away;
# tests/planning/test_environment.py checks this numerically.
#
# cap_holes: every open boundary loop but the insertion hole is capped (a cone from the
# loop's mean vertex, tdcr_mdn.planning.holes), so free space cannot leak through them:
# 26 loops (edges used by an odd number of triangles; 3-12 edges, 2.4-7.1 mm across
# before scaling, 6.6-20 mm after), 7 of them holes in the surface (short segments across
# 5 of them touched no triangle before capping; one is 0.13 m from the base, within the
# robot's reach) and 19 the rims of flaps (pieces of 1-3 triangles hanging off the
# surface); 115 triangles added. The home shape's clearance (22 mm) and the 0.24 m ahead
# of the base do not change.
_target_: tdcr_mdn.planning.load_environment
name: effusion
path: ${paths.root_dir}/../shared/data/effusion-region-6k-with-hole.stl
scale: 2.75
free_space: soup
cap_holes: true
base_pose:
  position: [0.0006, 0.0002, 0.0034]
  direction: [-0.248, 0.040, 0.968]
  roll: 0.0
