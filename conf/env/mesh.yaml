# Any user mesh (STL, OBJ, PLY): tdcr-plan env=mesh env.path=<file> env.scale=...
#   env.base_pose.position=[x,y,z] env.base_pose.direction=[dx,dy,dz]
# base_pose is in the mesh file's frame and units; scale (e.g. 0.001 for millimetres)
# is applied about base_pose.position. free_space: cavity (watertight, free = inside),
# outside (a watertight obstacle, free = outside it), soup (free = off the surface, motions
# must not cross it) or auto (cavity if watertight, else soup). cap_holes=true caps every
# open boundary loop but the insertion hole (the one the base sits in), so motions cannot
# leak through holes in an open surface (tdcr_mdn.planning.holes).
_target_: tdcr_mdn.planning.load_environment
name: mesh
path: ???
scale: 1.0
free_space: auto
cap_holes: false
base_pose:
  position: [0.0, 0.0, 0.0]
  direction: [0.0, 0.0, 1.0]
  roll: 0.0
