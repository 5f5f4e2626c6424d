"""Bad solver inputs raise errors that name the value and the allowed range."""

from __future__ import annotations

import numpy as np
import pytest
import torch


@pytest.mark.parametrize(
    ("tensions", "error", "match"),
    [
        ([[1.0, float("nan"), 0.0, 0.0]], ValueError, r"tensions\[0, 1\]=nan: must be finite"),
        ([[1.0, 0.0, float("inf"), 0.0]], ValueError, r"tensions\[0, 2\]=inf: must be finite"),
        ([[1.0, 0.0, 0.0]], ValueError, r"tensions: expected shape \[B, 4\], got \(1, 3\)"),
        ([1.0, 0.0, 0.0, 0.0], ValueError, r"expected shape \[B, 4\], got \(4,\)"),
        ([[-1.0, 0.0, 0.0, 0.0]], ValueError, r"tensions\[0, 0\]=-1\.0 N: tendons cannot push"),
        ([[0.0, 0.0, 0.0, 1e4]], ValueError, r"tensions\[0, 3\]=10000\.0 N: outside .*\[0, "),
        ("many", TypeError, r"tensions: expected a \[B, 4\] array"),
    ],
)
def test_bad_tensions(weightless_robot, tensions, error, match):
    with pytest.raises(error, match=match):
        weightless_robot.solve_tensions(tensions)


@pytest.mark.parametrize(
    ("d", "match"),
    [
        (
            [[0.0, 0.05, 0.0, 0.0]],
            r"displacements\[0, 1\]=0\.05 m: outside the allowed range "
            r"\[-0\.01, 0\.04\] m",
        ),
        ([[-0.02, 0.0, 0.0, 0.0]], r"displacements\[0, 0\]=-0\.02 m: outside"),
        ([[0.0, 0.0, 0.0, float("nan")]], r"displacements\[0, 3\]=nan: must be finite"),
        (np.zeros((2, 5)), r"displacements: expected shape \[B, 4\], got \(2, 5\)"),
        (np.zeros((0, 4)), r"empty batch"),
    ],
)
def test_bad_displacements(weightless_robot, d, match):
    with pytest.raises(ValueError, match=match):
        weightless_robot.solve_displacements(d)


def test_bad_tip_force(weightless_robot):
    with pytest.raises(ValueError, match=r"tip_force: expected shape \[B, 3\]"):
        weightless_robot.solve_tensions(torch.zeros(2, 4), tip_force=torch.zeros(2, 2))
    with pytest.raises(ValueError, match=r"tip_force: batch 1 does not match the 2 configs"):
        weightless_robot.solve_tensions(torch.zeros(2, 4), tip_force=torch.zeros(1, 3))
    with pytest.raises(ValueError, match=r"tip_force\[0, 2\]=nan"):
        weightless_robot.solve_tensions(torch.zeros(1, 4), tip_force=[[0.0, 0.0, float("nan")]])


def test_bad_warm_start(weightless_robot):
    sol = weightless_robot.solve_tensions(torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"init: strains of shape"):
        weightless_robot.solve_displacements(torch.zeros(3, 4), init=sol)
    with pytest.raises(TypeError, match=r"init: expected a RodSolution"):
        weightless_robot.solve_displacements(torch.zeros(2, 4), init="warm")


def test_numpy_and_list_inputs_accepted(weightless_robot):
    a = weightless_robot.solve_tensions(np.array([[1.0, 2.0, 0.0, 0.5]]))
    b = weightless_robot.solve_tensions([[1.0, 2.0, 0.0, 0.5]])
    assert a.positions.dtype == torch.float64
    assert torch.equal(a.positions, b.positions)
