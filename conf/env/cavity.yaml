# Default environment: a seeded, watertight chamber for the 0.2 m robot (base at the
# origin pointing along +z, an insertion port, floating sphere obstacles; ~6,000 triangles).
# See tdcr_mdn.planning.cavity for the geometry; override any argument, e.g. env.seed=3.
_target_: tdcr_mdn.planning.make_cavity
name: cavity
seed: 0
n_obstacles: 4
# every length above is for a 0.2 m robot: built around the composed robot, they are scaled
# by robot_length / design_length (1 for the reference robot; 2 for the 0.4 m rao_2seg)
robot_length: ${robot.length}
design_length: 0.2
