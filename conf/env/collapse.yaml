# Lung-collapse segmentation (Kuntz-Lab/Tendon_Robot_Learning, BSD-3), read from
# ../shared/data (not copied into the project). 3,361 triangles, one open piece with an
# insertion hole of radius ~6 mm centred at (0.6, -0.7, 2.0) mm; the cavity is on +z.
# Open mesh, so free space is the "soup" rule: the robot must not cross the surface.
#
# The 0.2 m robot's straight home shape does not fit the mesh as it is (the longest
# straight free segment through the hole is ~0.07 m near +z). So: the base sits at the
# hole's centre, the insertion direction is tilted 12 degrees from +z (towards +x/+y: the
# straight line through the hole that stays farthest from the walls), and the mesh is
# scaled x3.25 about the insertion point. Then the straight home shape (0..0.2 m along the
# base's +z) lies in free space with >= 13 mm clearance everywhere (the disks' radius is
# 10 mm) and the first surface ahead of the base is 0.24 m away;
# tests/planning/test_environment.py checks this numerically.
#
# cap_holes: every open boundary loop but the insertion hole is capped (a cone from the
# loop's mean vertex, tdcr_mdn.planning.holes). This mesh has none besides the insertion
# hole (23 edges, 16 mm across before scaling), so nothing is capped; the log says so.
_target_: tdcr_mdn.planning.load_environment
name: collapse
path: ${paths.root_dir}/../shared/data/collapse-segmentation-reoriented-with-hole-3k.stl
scale: 3.25
free_space: soup
cap_holes: true
base_pose:
  position: [0.0006, -0.0007, 0.0020]
  direction: [0.128, 0.161, 0.979]
  roll: 0.0
