# tdcr-import: real captures (PLY/PCD files plus a CSV of tendon displacements) -> one split
# folder (format: tdcr_mdn.data.importer). The three leading arguments are short for
# `capture_dir=... csv=... out_dir=...`; `--force` is short for `overwrite=true`:
#   tdcr-import captures/ captures.csv data/lab/test units=mm
#   tdcr-import captures/ captures.csv data/lab/test clean=false transform=base_T_cam.txt
defaults:
  - _self_
  - paths: default
  - hydra: default
  - robot: tdcr_4tendon  # the displacements must lie in its limits; kept in meta.json
  - sensor: d405_pair    # its crop / voxel / outlier settings clean each capture
  - optional lab: ${robot}  # the robot's own lab set-up (conf/lab/<robot>.yaml)
  - override hydra/help: import   # tdcr-import --help

capture_dir: ???         # folder of the PLY/PCD captures the CSV names
csv: ???                 # CSV: capture, one column per tendon, [trial]
out_dir: ???             # split folder to write: new, or a split folder it replaces
overwrite: false         # true (--force): replace whatever else is at out_dir (never an input)
units: m                 # unit of the displacement columns: m or mm
clean: true              # false: keep the points as read
transform: null          # text file with a 4x4 base-from-capture matrix (m); null: identity
threads: null            # compute threads (null: as they are)
