"""tdcr-import and the split folders: nothing lost, nothing silently wrong (issue 11).

Each test runs the console script (in process) on a synthetic capture folder and checks the
exit status, that the message names the path, and that nothing at the victim path changed.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from tdcr_mdn.data import split as split_module
from tdcr_mdn.data.datamodule import CloudDataModule
from tdcr_mdn.data.importer import import_captures
from tdcr_mdn.data.split import (
    DataFormatError,
    UnsafeOutputError,
    check_replaceable,
    load_split,
    write_split,
)
from tests.helpers.captures import run_console_script, write_capture_folder

TDCR_4TENDON = {
    "name": "tdcr_4tendon",
    "length": 0.2,
    "tendons": [{}] * 4,
    "displacement_limits": [-0.01, 0.04],
}


def _snapshot(path: Path) -> dict[str, bytes] | None:
    """Every file under ``path`` (or the file itself) by relative name, with its bytes."""
    if path.is_file():
        return {".": path.read_bytes()}
    if not path.exists():
        return None
    return {
        str(p.relative_to(path)): (p.read_bytes() if p.is_file() else b"<dir>")
        for p in sorted(path.rglob("*"))
    }


def _import(args: list[str], root: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = run_console_script(args, root)
    return code, capsys.readouterr().err


def _split_arrays(n: int = 3, scale: float = 1.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "configs": rng.uniform(0.0, 0.02, size=(n, 4)) * scale,
        "offsets": np.arange(n + 1) * 10,
        "points": rng.uniform(-0.05, 0.2, size=(n * 10, 3)),
        "trial": np.zeros(n * 10, dtype=np.int32),
    }


@pytest.fixture
def captures(tmp_path: Path) -> Path:
    folder, _ = write_capture_folder(tmp_path)
    return folder


@pytest.fixture
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Hydra's log folder, apart from the victims."""
    return tmp_path_factory.mktemp("logs")


def test_the_output_replaces_only_a_split_folder(
    tmp_path: Path, captures: Path, logs: Path, capsys, monkeypatch
) -> None:
    """Class 1: a folder of raw captures, the CSV, the capture folder, a folder of splits and
    `.` are refused (status 2, the path named, the bytes kept; --force never replaces an
    input); a split folder is replaced; a failed replacement leaves nothing behind."""
    csv = captures / "captures.csv"
    raw = tmp_path / "raw"  # someone's other captures
    shutil.copytree(captures, raw)
    lab = tmp_path / "lab"  # a data set folder with its splits
    write_split(lab / "train", meta={"source": "imported"}, **_split_arrays())
    victims = [
        (raw, []),
        (csv, []),
        (csv, ["--force"]),
        (captures, ["--force"]),
        (tmp_path, ["--force"]),  # holds the inputs
        (lab, []),
    ]
    for victim, flags in victims:
        before = _snapshot(victim)
        code, err = _import(
            [str(captures), str(csv), str(victim), "units=mm", *flags], logs, capsys
        )
        assert code == 2, (victim, flags)
        assert str(victim) in err and ("refusing" in err or "not a split folder" in err), err
        assert _snapshot(victim) == before, f"{victim} changed"
    # `.`: the working folder holds the captures; no EBUSY, no stray `..*.old` folder
    monkeypatch.chdir(tmp_path)
    listing = sorted(os.listdir(tmp_path))
    code, err = _import(["captures", "captures/captures.csv", ".", "units=mm"], logs, capsys)
    assert code == 2 and str(tmp_path) in err and "the input captures" in err, err
    assert sorted(os.listdir(tmp_path)) == listing
    # an explicit --force replaces a folder that is no input; a split folder needs none
    code, _ = _import([str(captures), str(csv), str(raw), "units=mm", "--force"], logs, capsys)
    assert code == 0 and load_split(raw).n_configs == 3
    assert _import([str(captures), str(csv), str(raw), "units=mm"], logs, capsys)[0] == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # the library writer (tdcr-simulate's too) refuses the same way
    before = _snapshot(captures)
    with pytest.raises(UnsafeOutputError, match=f"{captures}.*not a split folder"):
        write_split(captures, meta={"source": "simulated"}, **_split_arrays())
    assert _snapshot(captures) == before
    # a replacement that fails at the last rename puts the old split back, leaves no temp
    old = _snapshot(lab / "train")
    real_replace = os.replace

    def failing_replace(src, dst):
        if Path(src).is_dir() and Path(src).name.endswith(".tmp"):
            raise OSError(16, "Device or resource busy")
        return real_replace(src, dst)

    monkeypatch.setattr(split_module.os, "replace", failing_replace)
    with pytest.raises(OSError, match="busy"):
        write_split(lab / "train", meta={"source": "imported"}, **_split_arrays(n=2))
    monkeypatch.undo()
    assert _snapshot(lab / "train") == old
    assert sorted(os.listdir(lab)) == ["train"]


def test_displacements_and_points_outside_the_robot_are_refused(
    tmp_path: Path, captures: Path, logs: Path, capsys
) -> None:
    """Class 2: millimetres read as metres are refused at import (row, column, value, limits
    and the units hint) and at load (load_split and the datamodule); so are clouds in mm."""
    csv, out = captures / "captures.csv", tmp_path / "out"
    code, err = _import([str(captures), str(csv), str(out), "clean=false"], logs, capsys)
    assert code == 2 and not out.exists()
    assert "captures.csv row 2: column 'd2' = 10 m is outside tendon 1's displacement" in err
    assert "[-0.01, 0.04] m" in err and "units=mm" in err
    # a split written before the check (robot added to its meta afterwards) is refused at load
    data = tmp_path / "data"
    for name in ("train", "test"):
        write_split(data / name, meta={"source": "imported"}, **_split_arrays(n=4, scale=1e3))
        meta_file = data / name / "meta.json"
        meta = json.loads(meta_file.read_text())
        meta_file.write_text(json.dumps({**meta, "robot": TDCR_4TENDON}))
    with pytest.raises(DataFormatError, match=r"train/configs\.npy: configuration 0, tendon 0"):
        load_split(data / "train")
    with pytest.raises(DataFormatError, match=r"outside the robot's displacement limits.*in mm"):
        CloudDataModule(data, batch_size=2).setup("fit")
    other = tmp_path / "other"  # a test split of another robot than the training split
    write_split(other / "train", meta={"source": "imported", "robot": TDCR_4TENDON},
                **_split_arrays(n=4))  # fmt: skip
    write_split(other / "test", meta={"source": "imported", "robot": {**TDCR_4TENDON,
                "name": "other"}}, **_split_arrays(n=4))  # fmt: skip
    with pytest.raises(ValueError, match=r"test/meta.json: robot 'other' differs from .*'tdcr_4"):
        CloudDataModule(other, batch_size=2).setup(None)
    with pytest.raises(DataFormatError, match="displacement limits"):
        write_split(tmp_path / "w", meta={"source": "imported", "robot": TDCR_4TENDON},
                    **_split_arrays(scale=1e3))  # fmt: skip
    assert not (tmp_path / "w").exists()
    # captures in millimetres: named, with the hint (formerly "cannot reshape array of size 0")
    ply = captures / "c1_0.ply"
    cloud = o3d.io.read_point_cloud(str(ply))
    cloud.points = o3d.utility.Vector3dVector(np.asarray(cloud.points) * 1e3)
    assert o3d.io.write_point_cloud(str(ply), cloud)
    code, err = _import([str(captures), str(csv), str(out), "units=mm"], logs, capsys)
    assert code == 2 and not out.exists()
    assert f"row 5: {ply}: its points lie a median" in err and "points in mm?" in err, err


def test_truncated_or_warned_captures_are_refused(
    tmp_path: Path, captures: Path, logs: Path, capsys
) -> None:
    """Class 3: a capture holding fewer points than its header promises, or one its reader
    warns about, is refused naming the file (formerly: 95 of 300 points read, exit 0)."""
    csv, out = captures / "captures.csv", tmp_path / "out"
    ply, pcd = captures / "c0_0.ply", captures / "c2_1.pcd"
    whole = {ply: ply.read_bytes(), pcd: pcd.read_bytes()}
    for path, data in whole.items():
        path.write_bytes(data[: len(data) // 3])
        code, err = _import([str(captures), str(csv), str(out), "units=mm"], logs, capsys)
        assert code == 2 and not out.exists()
        assert f"{path}: truncated: its header promises 300 points" in err, err
        path.write_bytes(data)
    # an ASCII PLY with a broken number: the header and line count are fine, the reader warns
    lines = ["ply", "format ascii 1.0", "element vertex 300", *(f"property double {c}" for c in
             "xyz"), "end_header"]  # fmt: skip
    body = [" ".join(f"{v:.6f}" for v in row) for row in np.asarray(o3d.io.read_point_cloud(
        str(ply)).points)]  # fmt: skip
    body[100] = "0.001 abc 0.1"
    ply.write_text("\n".join(lines + body) + "\n")
    code, err = _import([str(captures), str(csv), str(out), "units=mm"], logs, capsys)
    assert code == 2 and not out.exists()
    assert f"row 3: {ply}: the point-cloud reader reports:" in err, err


def test_one_capture_file_for_two_rows_is_refused(
    tmp_path: Path, captures: Path, logs: Path, capsys
) -> None:
    """Class 4: one file for two trials, for two configurations, by another spelling of its
    path, or its copy under another name: refused naming both rows."""
    rows = (captures / "captures.csv").read_text().splitlines()
    shutil.copy(captures / "c1_0.ply", captures / "copy.ply")
    edits = {
        "two trials": (2, rows[1].split(",")[0], "rows 2 and 3 name the same file"),
        "two configurations": (4, rows[1].split(",")[0], "rows 2 and 5 name the same file"),
        "another spelling": (3, "./sub/../c0_1.pcd", "rows 2 and 4 name the same file"),
        "a copy": (1, "copy.ply", "rows 2 and 5 name files of identical content"),
    }
    (captures / "sub").mkdir()
    out = tmp_path / "out"
    for case, (index, name, message) in edits.items():
        edited = list(rows)
        edited[index] = ",".join([name, *edited[index].split(",")[1:]])
        bad = captures / "bad.csv"
        bad.write_text("\n".join(edited) + "\n")
        code, err = _import([str(captures), str(bad), str(out), "units=mm"], logs, capsys)
        assert code == 2 and not out.exists(), case
        assert f"bad.csv {message}" in err, (case, err)


def test_messages_name_the_file_and_the_encoding(
    tmp_path: Path, captures: Path, logs: Path, capsys
) -> None:
    """Class 5: a split folder that is a file, CSVs in UTF-16 or Latin-1, a meta.json in
    UTF-16: each message names the file and the cause; a UTF-8 BOM is accepted."""
    text = (captures / "captures.csv").read_text()
    out = tmp_path / "out"
    bom = captures / "bom.csv"
    bom.write_bytes(text.encode("utf-8-sig"))
    assert _import([str(captures), str(bom), str(out), "units=mm"], logs, capsys)[0] == 0
    assert load_split(out).n_configs == 3
    for name, data, cause in (
        ("utf16.csv", text.encode("utf-16"), "UTF-16-LE"),
        ("latin1.csv", text.replace("capture", "captüre", 1).encode("latin-1"), "not UTF-8"),
    ):
        (captures / name).write_bytes(data)
        code, err = _import([str(captures), str(captures / name), str(out), "units=mm"], logs,
                            capsys)  # fmt: skip
        assert code == 2, name
        assert f"{captures / name}: text encoded as {cause}" in err and "iconv" in err, err
    # a split "folder" that is a file
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataFormatError, match=f"{tmp_path / 'file'}: is a file, not a split"):
        load_split(tmp_path / "file")
    # meta.json in UTF-16
    meta_file = out / "meta.json"
    meta_file.write_bytes(meta_file.read_text().encode("utf-16"))
    with pytest.raises(DataFormatError, match=f"{meta_file}: text encoded as UTF-16-LE"):
        load_split(out)
    # a clean-up setting of the wrong type names its key (formerly a numpy or open3d error)
    cleanup = {"crop_min": (-1, -1, -1), "crop_max": (1, 1, 1), "voxel_size": "fine",
               "outlier_neighbors": 0, "outlier_std_ratio": 1.0}  # fmt: skip
    with pytest.raises(ValueError, match=r"cleanup\.voxel_size='fine': expected a finite float"):
        import_captures(captures, captures / "captures.csv", tmp_path / "o3", units="mm",
                        cleanup=cleanup)  # fmt: skip
    # a transform file in UTF-16
    transform = tmp_path / "t.txt"
    transform.write_bytes("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n".encode("utf-16"))
    args = [str(captures), str(captures / "captures.csv"), str(tmp_path / "o2"), "units=mm"]
    code, err = _import([*args, f"transform={transform}"], logs, capsys)
    assert code == 2 and f"{transform}: text encoded as UTF-16-LE" in err, err


def test_force_never_replaces_the_working_folder_its_ancestors_or_a_folder_of_folders(
    tmp_path: Path, monkeypatch
) -> None:
    """``overwrite=true`` is for the place of a split folder, not for a project: the working
    folder, its ancestors, the home folder and any folder holding folders are refused."""
    project = tmp_path / "project"
    (project / "src").mkdir(parents=True)
    (project / "README.md").write_text("mine")
    monkeypatch.chdir(project / "src")
    for victim in (project / "src", project, tmp_path, Path.home()):
        with pytest.raises(UnsafeOutputError, match="even with overwrite=true"):
            check_replaceable(victim, overwrite=True)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UnsafeOutputError, match="a folder holding folders"):
        check_replaceable(project, overwrite=True)
    assert (project / "README.md").read_text() == "mine"
    flat = tmp_path / "flat"  # a folder of files only may be replaced when asked
    flat.mkdir()
    (flat / "x.txt").write_text("x")
    check_replaceable(flat, overwrite=True)
    with pytest.raises(UnsafeOutputError, match="not a split folder"):
        check_replaceable(flat)
