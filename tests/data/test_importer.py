"""tdcr-import: a synthetic capture folder round-trips; bad rows are named by row number."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from hydra.errors import ConfigCompositionException

from tdcr_mdn.cli import import_captures as command
from tdcr_mdn.data import load_split
from tdcr_mdn.data.importer import CaptureImportError, import_captures
from tests.helpers.configs import compose_config

CONFIGS_MM = [(0.0, 10.0, 0.0, 2.5), (5.0, 0.0, 0.0, 0.0), (0.0, 0.0, 20.0, -1.0)]


def _write_cloud(path: Path, points: np.ndarray) -> None:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    assert o3d.io.write_point_cloud(str(path), pcd)


@pytest.fixture
def capture_folder(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    rng = np.random.default_rng(0)
    folder = tmp_path / "captures"
    folder.mkdir()
    lines = ["capture,d1,d2,d3,d4,trial"]
    clouds = {}
    for i, config in enumerate(CONFIGS_MM):
        for trial in (1, 0):
            name = f"c{i}_{trial}.{'pcd' if trial else 'ply'}"
            z = rng.uniform(0.0, 0.2, 300)
            clouds[name] = np.stack([0.003 * np.cos(z * 90), 0.003 * np.sin(z * 90), z], axis=1)
            _write_cloud(folder / name, clouds[name])
            lines.append(",".join([name, *map(str, config), str(trial)]))
    (folder / "captures.csv").write_text("\n".join(lines) + "\n")
    return folder, clouds


def main(argv: list[str], root: Path) -> int:
    """Run the console script ``tdcr-import *argv`` in this process; its exit status."""
    argv = [*argv, f"paths.root_dir={root}"]  # Hydra's log folder
    old = sys.argv
    sys.argv = ["tdcr-import", *argv]
    try:
        command.main()
    except SystemExit as exit:
        return int(exit.code or 0)
    finally:
        sys.argv = old
    return 0


def test_round_trip_without_cleanup(tmp_path: Path, capture_folder) -> None:
    folder, clouds = capture_folder
    out = tmp_path / "lab" / "train"
    assert (
        main(
            [str(folder), str(folder / "captures.csv"), str(out), "units=mm", "clean=false"],
            tmp_path,
        )
        == 0
    )
    split = load_split(out)
    assert split.meta["source"] == "imported" and split.backbones is None
    assert split.n_configs == 3 and split.n_tendons == 4 and split.n_trials == 2
    np.testing.assert_allclose(split.configs, np.array(CONFIGS_MM) * 1e-3, rtol=1e-6)
    for i in range(3):
        trials = split.cloud_trials(i)
        np.testing.assert_array_equal(trials, [1] * 300 + [0] * 300)  # row order kept
        expected = np.concatenate([clouds[f"c{i}_1.pcd"], clouds[f"c{i}_0.ply"]])
        np.testing.assert_allclose(split.cloud(i), expected, atol=1e-7)


def test_cleanup_and_transform(tmp_path: Path, capture_folder) -> None:
    folder, _ = capture_folder
    transform = np.eye(4)
    transform[:3, 3] = [0.0, 0.0, 1.0]  # captures 1 m below the base frame's origin
    cleanup = {
        "crop_min": (-0.1, -0.1, 1.0),
        "crop_max": (0.1, 0.1, 1.1),
        "voxel_size": 0.004,
        "outlier_neighbors": 8,
        "outlier_std_ratio": 3.0,
    }
    split = import_captures(
        folder, folder / "captures.csv", tmp_path / "s", units="mm", cleanup=cleanup,
        transform=transform,
    )  # fmt: skip
    assert split.points[:, 2].min() >= 1.0 and split.points[:, 2].max() <= 1.1
    assert 0 < split.n_points < 6 * 300 / 2  # cropped to half the length, then voxelised
    assert split.meta["cleanup"]["voxel_size"] == 0.004
    # The shipped sensor config is the default clean-up of the command line.
    assert (
        main([str(folder), str(folder / "captures.csv"), str(tmp_path / "d"), "units=mm"], tmp_path)
        == 0
    )
    assert 0 < load_split(tmp_path / "d").n_points < 1800


BAD_ROWS = [  # (row index in the file's lines, what it becomes, the expected message)
    (2, lambda r: r.replace(",10.0,", ",abc,"), r"row 3: column 'd2' = 'abc' is not a number"),
    (2, lambda r: r.replace(",10.0,", ",nan,"), r"row 3: column 'd2' = 'nan' is not finite"),
    (4, lambda r: "c1_0.ply,5.0,0.0,0.0", "row 5: 4 fields, the header has 6"),
    (1, lambda r: r.replace("c0_1.pcd", "gone.ply"), r"row 2: capture file 'gone.ply' not found"),
    (1, lambda r: r.replace("c0_1.pcd", "notes.txt"), "row 2: notes.txt: unsupported capture"),
    (6, lambda r: r[:-1] + "-1", r"row 7: column 'trial' = '-1', expected an integer >= 0"),
    (3, lambda r: r[:-1] + "0", "row 5: trial 0 repeats row 4"),
    (0, lambda r: r.replace("capture", "file"), "row 1: header .* lacks the 'capture' column"),
]


@pytest.mark.parametrize(("index", "edit", "match"), BAD_ROWS)
def test_bad_rows_are_named(tmp_path: Path, capture_folder, index, edit, match, capsys) -> None:
    folder, _ = capture_folder
    rows = (folder / "captures.csv").read_text().splitlines()
    rows[index] = edit(rows[index])
    (folder / "bad.csv").write_text("\n".join(rows) + "\n")
    (folder / "notes.txt").write_text("not a cloud")
    with pytest.raises(CaptureImportError, match=match):
        import_captures(folder, folder / "bad.csv", tmp_path / "s", units="mm")
    assert not (tmp_path / "s").exists()
    assert (
        main([str(folder), str(folder / "bad.csv"), str(tmp_path / "s"), "clean=false"], tmp_path)
        == 2
    )
    assert "bad.csv row" in capsys.readouterr().err


def test_empty_capture_file_is_named(tmp_path: Path, capture_folder) -> None:
    folder, _ = capture_folder
    (folder / "c2_0.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    with pytest.raises(CaptureImportError, match=r"row 7: capture file 'c2_0.ply' holds no"):
        import_captures(folder, folder / "captures.csv", tmp_path / "s")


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
        compose_config("import", *base, "clean=false", f"transform={tmp_path}/shift.txt")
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
