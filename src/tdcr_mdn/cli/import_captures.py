"""``tdcr-import``: real captures (PLY/PCD files plus a CSV) into a split folder.

``tdcr-import CAPTURE_DIR CSV OUT_DIR [overrides]``: the three leading arguments are short
for ``capture_dir=CAPTURE_DIR csv=CSV out_dir=OUT_DIR`` (``conf/import.yaml``), ``--force``
for ``overwrite=true``. Each capture gets the clean-up of the composed ``sensor``
(``clean=false``: none); the displacements are checked against the composed ``robot``; the
CSV format is that of ``tdcr_mdn.data.importer``. A bad row or file, or an output that is not
a split folder, exits with status 2, naming the row or the path.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue

from tdcr_mdn.cli import CONF_DIR, register_configs
from tdcr_mdn.config import build
from tdcr_mdn.data import DataSplit
from tdcr_mdn.data.importer import import_captures
from tdcr_mdn.robot.config import RobotSpec, robot_config
from tdcr_mdn.sim.sensor import SensorConfig
from tdcr_mdn.threads import compute_threads

# the schemas of the config groups this app composes
register_configs(sensor=SensorConfig, robot=RobotSpec)

POSITIONAL = ("capture_dir", "csv", "out_dir")
"""The keys of the leading arguments, in order."""
FORCE = "--force"
"""The flag that is short for ``overwrite=true``."""


def _quoted(value: str) -> str:
    """``value`` as a quoted override value: a path may hold spaces, commas or quotes
    (backslashes before a quote or at the end are doubled, quotes escaped)."""
    escaped = re.sub(r"(\\*)('|$)", lambda m: 2 * m.group(1) + ("\\'" if m.group(2) else ""), value)
    return f"'{escaped}'"


def shorthand_overrides(argv: Sequence[str]) -> list[str]:
    """Hydra arguments of a command line whose first (up to three) arguments are the capture
    folder, the CSV and the output split: those become ``capture_dir=``, ``csv=`` and
    ``out_dir=`` overrides; ``--force`` (anywhere) becomes ``overwrite=true``; the rest
    (``key=value``, Hydra flags) stay as they are."""
    args = [arg for arg in argv if arg != FORCE]
    force = ["overwrite=true"] if len(args) < len(argv) else []
    leading = []
    for key in POSITIONAL:
        if not args or "=" in args[0] or args[0].startswith("-"):
            break
        leading.append(f"{key}={_quoted(args.pop(0))}")
    return leading + force + args


def run(cfg: DictConfig) -> DataSplit:
    """Import ``cfg.capture_dir`` and ``cfg.csv`` into the split folder ``cfg.out_dir``."""
    with compute_threads(cfg.get("threads")):
        sensor = build(SensorConfig, cfg.sensor, field="sensor")
        robot = OmegaConf.to_container(cfg.robot, resolve=True)
        robot_config(robot)  # a robot that cannot be built names its bad key here
        return import_captures(
            str(cfg.capture_dir),
            str(cfg.csv),
            str(cfg.out_dir),
            units=str(cfg.units),
            cleanup=sensor.cleanup if cfg.clean else None,
            transform=None if cfg.transform is None else str(cfg.transform),
            robot=robot,
            overwrite=bool(cfg.overwrite),
        )


@hydra.main(config_path=str(CONF_DIR), config_name="import", version_base="1.3")
def app(cfg: DictConfig) -> None:
    """The Hydra app: import, report the split (or the error, with exit status 2)."""
    try:
        split = run(cfg)
    except (ValueError, OSError, MissingMandatoryValue) as err:  # bad input, or a path not given
        print(f"tdcr-import: error: {str(err).splitlines()[0]}", file=sys.stderr)
        sys.exit(2)
    print(
        f"tdcr-import: wrote {split.path} ({split.n_configs} configurations, "
        f"{split.n_points} points, {split.n_tendons} tendons)"
    )


def main() -> None:
    """Console script ``tdcr-import`` (leading arguments as in :func:`shorthand_overrides`)."""
    sys.argv[1:] = shorthand_overrides(sys.argv[1:])
    app()


if __name__ == "__main__":
    main()
