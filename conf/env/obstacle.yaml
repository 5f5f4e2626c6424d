# One closed obstacle in open space beside the 0.2 m robot (base at the origin pointing
# along +z): free space is outside it (the "outside" rule; a motion collides when it
# crosses the surface). A sphere of radius 35 mm centred 70 mm from the axis at 100 mm
# height, where the bent shapes sweep (about 15 % of random displacements bring the body
# into it); the straight home shape stays 35 mm clear of it (25 mm for the 10 mm disks).
# The seed turns it about the axis. See tdcr_mdn.planning.cavity.make_obstacle; e.g.
# env.shape=box env.extents=[0.06,0.06,0.08] env.rounding=0.01, or env.azimuth_deg=90.
_target_: tdcr_mdn.planning.cavity.make_obstacle
name: obstacle
seed: 0
shape: sphere
radius: 0.035
axis_distance: 0.07
height: 0.10
# every length above is for a 0.2 m robot: built around the composed robot, they are scaled
# by robot_length / design_length (1 for the reference robot; 2 for the 0.4 m rao_2seg)
robot_length: ${robot.length}
design_length: 0.2
