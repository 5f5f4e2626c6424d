# Lung-collapse segmentation (Kuntz-Lab/Tendon_Robot_Learning, BSD-3), read from
# ../shared/data (not copied into the project). 3,361 triangles, one open piece with an
# insertion hole of radius ~6 mm centred at (0.6, -0.7, 2.0) mm; the cavity is on +z.
#
# The 0.2 m robot's straight home shape does not fit the mesh as it is (the longest
# straight free segment from the hole is ~0.09 m). So: the base sits at the hole's centre,
# the insertion direction is tilted 26 degrees from +z towards -y/-x (the longest free
# segment through the hole that keeps its distance from the walls), and the mesh is
# scaled x3 about the insertion point. Then the straight home shape (0..0.2 m along the
# base's +z) lies in free space with >= 10 mm clearance beyond 2 cm from the base, and
# the first surface ahead of the base is 0.27 m away (tests/planning/test_environment.py
# checks this numerically).
_target_: tdcr_mdn.planning.load_environment
name: collapse
path: ${paths.root_dir}/../shared/data/collapse-segmentation-reoriented-with-hole-3k.stl
scale: 3.0
free_space: soup
base_pose:
  position: [0.0006, -0.0007, 0.0020]
  direction: [-0.17, -0.40, 0.90]
  roll: 0.0
