# tdcr-import --help (template: conf/hydra/default.yaml)
app_name: tdcr-import
header: |
  tdcr-import: real captures (PLY/PCD files plus a CSV of tendon displacements) into one split
  folder, cleaned with the sensor's settings and checked against the robot's limits.

  Usage: tdcr-import CAPTURE_DIR CSV OUT_DIR [--force] [group=option ...] [key=value ...]
    (short for capture_dir=CAPTURE_DIR csv=CSV out_dir=OUT_DIR; --force: overwrite=true)
    tdcr-import captures/ captures.csv data/lab/test units=mm
    tdcr-import captures/ captures.csv data/lab/test clean=false transform=base_T_cam.txt
