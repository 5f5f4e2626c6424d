import json

import numpy as np
import pytest
from matplotlib.figure import Figure

from tdcr_mdn.plotting import equal_axes_3d, figure_manifest, replace_figures


def test_equal_axes_3d_is_a_cube_around_the_points():
    ax = Figure().add_subplot(projection="3d")
    points = np.array([[0.0, 0.0, 0.0], [10.0, 2.0, 4.0]])
    equal_axes_3d(ax, points, margin=1.0, unit="m")
    limits = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
    np.testing.assert_allclose(limits[:, 1] - limits[:, 0], 12.0)
    np.testing.assert_allclose(limits.mean(axis=1), [5.0, 1.0, 2.0])
    assert ax.get_xlabel() == "x [m]"


def test_replace_figures_removes_only_what_the_writer_wrote_before(tmp_path):
    out = tmp_path / "figures"
    out.mkdir()
    for name in ("a_k01.png", "a_k02.png", "a_k03.png", "b_k01.png", "notes.txt"):
        (out / name).write_text(name)
    # no manifest yet: nothing is deleted, the first manifest is written
    assert replace_figures(out, "a", [out / "a_k01.png", out / "a_k02.png"]) == []
    assert replace_figures(out, "b", [out / "b_k01.png"]) == []
    # the writer now has one job: its other figure goes, a_k03 (never listed) and the others stay
    assert replace_figures(out, "a", [out / "a_k01.png"]) == [(out / "a_k02.png").resolve()]
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "a_k01.png",
        "a_k03.png",
        "b_k01.png",
        "notes.txt",
    ]
    assert json.loads(figure_manifest(out, "a").read_text())["files"] == ["a_k01.png"]
    # a file the manifest lists that is already gone, or a manifest pointing outside: no harm
    (out / "a_k01.png").unlink()
    outside = tmp_path / "keep.png"
    outside.write_text("keep")
    figure_manifest(out, "a").write_text(json.dumps({"files": ["a_k01.png", "../keep.png"]}))
    assert replace_figures(out, "a", []) == []
    assert outside.is_file()
    with pytest.raises(ValueError, match="not inside"):
        replace_figures(out, "a", [outside])
    with pytest.raises(ValueError, match=r"writer='\.\./x'"):
        replace_figures(out, "../x", [])
