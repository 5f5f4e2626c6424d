import numpy as np
from matplotlib.figure import Figure

from tdcr_mdn.plotting import equal_axes_3d


def test_equal_axes_3d_is_a_cube_around_the_points():
    ax = Figure().add_subplot(projection="3d")
    points = np.array([[0.0, 0.0, 0.0], [10.0, 2.0, 4.0]])
    equal_axes_3d(ax, points, margin=1.0, unit="m")
    limits = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
    np.testing.assert_allclose(limits[:, 1] - limits[:, 0], 12.0)
    np.testing.assert_allclose(limits.mean(axis=1), [5.0, 1.0, 2.0])
    assert ax.get_xlabel() == "x (m)"
