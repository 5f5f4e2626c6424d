# Default environment: a seeded, watertight chamber for the 0.2 m robot (base at the
# origin pointing along +z, an insertion port, floating sphere obstacles; ~6,000 triangles).
# See tdcr_mdn.planning.cavity for the geometry; override any argument, e.g. env.seed=3.
_target_: tdcr_mdn.planning.make_cavity
name: cavity
seed: 0
n_obstacles: 4
