"""tdcr-import as a Hydra app: leading arguments, the composed clean-up, errors with status 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hydra.errors import ConfigCompositionException

from tdcr_mdn.cli import import_captures as command
from tests.helpers.captures import run_console_script as main
from tests.helpers.captures import write_capture_folder
from tests.helpers.configs import compose_config


@pytest.fixture
def capture_folder(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    return write_capture_folder(tmp_path)


def test_leading_arguments_are_short_for_overrides() -> None:
    shorthand = command.shorthand_overrides
    assert shorthand(["caps", "c.csv", "out", "units=mm"]) == [
        "capture_dir='caps'",
        "csv='c.csv'",
        "out_dir='out'",
        "units=mm",
    ]
    assert shorthand(["caps", "csv=c.csv", "out_dir=o"]) == [
        "capture_dir='caps'",
        "csv=c.csv",
        "out_dir=o",
    ]
    assert shorthand(["--cfg", "job"]) == ["--cfg", "job"]
    odd = "/tmp/my captures, it's"  # spaces, a comma and a quote survive Hydra's parser
    cfg = compose_config("import", *shorthand([odd, "c.csv", "out"]))
    assert (cfg.capture_dir, cfg.csv, cfg.out_dir) == (odd, "c.csv", "out")


def test_the_app_composes_the_sensor_clean_up(tmp_path: Path, capture_folder) -> None:
    folder, clouds = capture_folder
    base = command.shorthand_overrides(
        [str(folder), str(folder / "captures.csv"), str(tmp_path / "s")]
    )
    cfg = compose_config("import", *base, "units=mm", "sensor.voxel_size=0.01")
    split = command.run(cfg)
    assert split.meta["cleanup"]["voxel_size"] == 0.01
    assert split.meta["cleanup"]["crop_min"] == list(cfg.sensor.crop_min)
    shift = np.eye(4)
    shift[:3, 3] = [0.0, 0.0, 1.0]
    np.savetxt(tmp_path / "shift.txt", shift)
    raw = command.run(
        compose_config(
            "import", *base, "units=mm", "clean=false", f"transform={tmp_path}/shift.txt"
        )
    )
    assert raw.meta["cleanup"] is None and raw.n_points == 6 * 300
    np.testing.assert_allclose(raw.cloud(0)[300:], clouds["c0_0.ply"] + [0.0, 0.0, 1.0], atol=1e-6)


def test_the_app_refuses_bad_settings(tmp_path: Path, capture_folder) -> None:
    folder, _ = capture_folder
    base = [str(folder), str(folder / "captures.csv"), str(tmp_path / "s")]
    with pytest.raises(ConfigCompositionException, match=r"'unit'"):
        compose_config("import", *command.shorthand_overrides([*base, "unit=mm"]))
    with pytest.raises(ConfigCompositionException, match=r"sensor\.voxel_size"):
        compose_config("import", *command.shorthand_overrides([*base, "sensor.voxel_size=fine"]))
    with pytest.raises(ValueError, match=r"units='cm': allowed \['m', 'mm'\]"):
        command.run(compose_config("import", *command.shorthand_overrides([*base, "units=cm"])))
    assert main([*base, "transform=/no/such/file.txt"], tmp_path) == 2
    assert not (tmp_path / "s").exists()


def test_missing_paths_are_named(tmp_path: Path, capsys) -> None:
    assert main(["units=mm"], tmp_path) == 2
    assert "tdcr-import: error: Missing mandatory value: capture_dir" in capsys.readouterr().err
