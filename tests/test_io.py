import json
import os
import stat

import matplotlib.figure
import numpy as np
import pytest

from tdcr_mdn.data import write_split
from tdcr_mdn.io import (
    atomic_open,
    atomic_save_npy,
    atomic_savefig,
    atomic_write_json,
    created_mode,
    sha256_file,
)
from tests.data.test_split import META, _arrays


def test_atomic_write_replaces_whole_file(tmp_path):
    path = tmp_path / "sub" / "a.json"
    atomic_write_json(path, {"b": 1, "a": [1, 2]})
    assert json.loads(path.read_text()) == {"a": [1, 2], "b": 1}
    assert path.read_text().index('"a"') < path.read_text().index('"b"')  # sorted keys
    assert [p.name for p in path.parent.iterdir()] == ["a.json"]


def test_failed_write_leaves_original_and_no_temp_file(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("original")
    with pytest.raises(RuntimeError, match="boom"), atomic_open(path, "w") as f:
        f.write("half")
        raise RuntimeError("boom")
    assert path.read_text() == "original"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_atomic_save_npy_round_trip_and_hash(tmp_path):
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    digest = atomic_save_npy(tmp_path / "a.npy", a)
    assert digest == sha256_file(tmp_path / "a.npy")
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), a)
    assert atomic_save_npy(tmp_path / "b.npy", a.copy()) == digest  # same bytes for same array


def test_atomic_open_rejects_append_mode(tmp_path):
    with pytest.raises(ValueError, match="mode='a'"), atomic_open(tmp_path / "x", "a"):
        pass


def test_json_is_strict_non_finite_floats_become_null(tmp_path):
    file = tmp_path / "report.json"
    atomic_write_json(
        file, {"p": float("nan"), "rates": (1.0, np.float64("inf"), -np.inf), "n": 3, "s": "NaN"}
    )
    text = file.read_text()
    assert "NaN" not in text.replace('"NaN"', "") and "Infinity" not in text
    # the strict parser refuses bare NaN; this file passes it
    back = json.loads(text, parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))
    assert back == {"p": None, "rates": [1.0, None, None], "n": 3, "s": "NaN"}


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_atomic_writes_honour_the_umask_like_open(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write_json(tmp_path / "a.json", {"a": 1})
        atomic_save_npy(tmp_path / "b.npy", np.zeros(3))
        atomic_savefig(matplotlib.figure.Figure(), tmp_path / "c.png")
        with atomic_open(tmp_path / "d.txt", "w") as f:
            f.write("d")
        with open(tmp_path / "plain.txt", "w") as f:  # what a normal open gives
            f.write("plain")
        assert created_mode() == 0o666 & ~umask
        assert created_mode(directory=True) == 0o777 & ~umask
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == dict.fromkeys(
        ["a.json", "b.npy", "c.png", "d.txt", "plain.txt"], 0o666 & ~umask
    )


def test_a_written_split_folder_and_its_files_are_group_readable(tmp_path):
    old = os.umask(0o022)
    try:
        write_split(tmp_path / "train", meta=META, **_arrays())
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "train").stat().st_mode) == 0o755
    assert {stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "train").iterdir()} == {0o644}
