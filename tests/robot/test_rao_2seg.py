"""The two-segment robot of Rao et al. 2021 (conf/robot/rao_2seg.yaml) and what it needs:
disks given per segment, its published example, its lab set-up and environments built
around it, data presets that scale to six tendons, stored limits in float32."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from tdcr_mdn.data.presets import DataPreset
from tdcr_mdn.planning.cavity import make_cavity, make_obstacle
from tdcr_mdn.robot import TendonRobot
from tdcr_mdn.robot.config import robot_config
from tests.helpers.configs import compose_config
from tests.helpers.paths import CONF_DIR
from tests.helpers.robot_configs import robot_cfg

RAO = CONF_DIR / "robot" / "rao_2seg.yaml"


def rao_cfg(**overrides):
    return robot_cfg(RAO, **overrides)


def test_the_published_parameters():
    rc = robot_config(rao_cfg())
    assert rc.length == 0.4 and rc.backbone_radius == 0.0007 and rc.youngs_modulus == 54e9
    assert rc.segment_ends == (0.2, 0.4)
    assert [t.end for t in rc.tendons] == [0.2, 0.2, 0.2, None, None, None]
    assert [round(math.degrees(t.angle)) for t in rc.tendons] == [90, -30, 210] * 2
    # ten disks per section, 20 mm apart, the last of each at its section's end
    np.testing.assert_allclose(rc.disks.arc_lengths, 0.02 * np.arange(1, 21), atol=1e-15)
    assert rc.disks.count == 20 and rc.disks.mass == 2e-4
    # 0.0115 kg/m published as mass per length
    assert rc.density * math.pi * rc.backbone_radius**2 == pytest.approx(0.0115, rel=1e-3)
    robot = TendonRobot.from_config(OmegaConf.to_container(rao_cfg()))
    nodes = robot.arc_length.numpy()  # a node at every disk
    assert np.isin(np.round(0.02 * np.arange(1, 21), 12), np.round(nodes, 12)).all()


@pytest.mark.parametrize("backend", ["compiled", "torch"])
def test_the_published_example_bends_section_one_by_ninety_degrees(backend):
    """8 N on a section-1 tendon, no gravity: section 1 an arc of curvature tau r / EI per
    unit of reference arc length (90.03 degrees over its 0.2 m), section 2 straight."""
    robot = TendonRobot.from_config(OmegaConf.to_container(rao_cfg(**{"solver.backend": backend})))
    sol = robot.solve_tensions(torch.tensor([[8.0, 0, 0, 0, 0, 0]], dtype=torch.float64))
    assert bool(sol.converged[0])
    s = sol.arc_length.numpy()
    rot = sol.rotations[0].numpy()
    at = int(np.argmin(np.abs(s - 0.2)))
    bend = math.degrees(math.acos(np.clip(rot[at][2, 2], -1, 1)))
    ei = 54e9 * math.pi * 0.0007**4 / 4
    expected = math.degrees(8.0 * 0.01 / ei * 0.2)
    assert bend == pytest.approx(expected, abs=1e-6) and bend == pytest.approx(90.0, abs=0.05)
    # beyond the termination the backbone keeps its direction
    np.testing.assert_allclose(rot[-1][:, 2], rot[at][:, 2], atol=1e-9)


def test_disks_per_segment_even_spacing_and_errors():
    cfg = rao_cfg(**{"disks.per_segment": [{"count": 4}, {"count": 2}]})
    np.testing.assert_allclose(
        robot_config(cfg).disks.arc_lengths, [0.05, 0.1, 0.15, 0.2, 0.3, 0.4], atol=1e-15
    )
    with pytest.raises(ValueError, match=r"disks.per_segment has 1 entries: .* make 2 segments"):
        robot_config(rao_cfg(**{"disks.per_segment": [{"count": 4}]}))
    with pytest.raises(ValueError, match=r"disks.per_segment\[1\]: 11 disks 0.02 m apart"):
        robot_config(
            rao_cfg(**{"disks.per_segment": [{"count": 10}, {"count": 11, "spacing": 0.02}]})
        )
    with pytest.raises(ValueError, match=r"leave disks\.count and disks\.arc_lengths unset"):
        robot_config(rao_cfg(**{"disks.count": 20}))
    with pytest.raises(ValueError, match=r"disks.per_segment\[0\].count=-1"):
        robot_config(rao_cfg(**{"disks.per_segment": [{"count": -1}, {"count": 2}]}))


def test_the_reference_robot_keeps_its_disks():
    rc = robot_config(robot_cfg())
    assert rc.disks.count == 9 and rc.disks.arc_lengths is None


def test_data_presets_scale_to_the_tendon_count():
    preset = DataPreset(name="x", grid_points=8)
    assert preset.points_per_tendon(4) == 8  # the reference robot: 4,096 candidates
    assert preset.points_per_tendon(6) == 5  # 15,625 <= 20,000 < 6 ** 6
    assert DataPreset(name="x", grid_points=3).points_per_tendon(6) == 3
    assert DataPreset(name="x", grid_points=8, max_grid_size=2).points_per_tendon(6) == 2
    with pytest.raises(ValueError, match=r"data\.max_grid_size=1"):
        DataPreset(name="x", max_grid_size=1)


def test_the_lab_set_up_follows_the_robot():
    rao = compose_config("simulate", "robot=rao_2seg")
    assert [c.position[0] for c in rao.sensor.cameras] == [0.8, -0.8]
    assert list(rao.uncertainty.tendon_scale) == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    assert rao.sensor.crop_max[2] == 0.45
    reference = compose_config("simulate")
    sensor = OmegaConf.load(CONF_DIR / "sensor" / "d405_pair.yaml")
    assert [c.position for c in reference.sensor.cameras] == [c.position for c in sensor.cameras]
    assert list(reference.uncertainty.tendon_scale) == [1.0, 1.0, 1.0, 1.5]
    for name in ("plan", "risk", "bench"):
        assert len(compose_config(name, "robot=rao_2seg").uncertainty.tendon_scale) == 6
    assert "tendon_scale" in compose_config("simulate", "robot=rao_2seg", "~lab").uncertainty
    assert compose_config("simulate", "robot=rao_2seg", "~lab").sensor.cameras[0].position[0] == 0.4


def test_environments_scale_with_the_robot_length():
    small = make_cavity(0, sections=16, arc_points=8, obstacle_subdivisions=1)
    same = make_cavity(0, sections=16, arc_points=8, obstacle_subdivisions=1,
                       robot_length=0.2, design_length=0.2)  # fmt: skip
    large = make_cavity(0, sections=16, arc_points=8, obstacle_subdivisions=1,
                        robot_length=0.4, design_length=0.2)  # fmt: skip
    np.testing.assert_array_equal(small.mesh.vertices, same.mesh.vertices)
    np.testing.assert_allclose(large.mesh.vertices, 2 * small.mesh.vertices, atol=1e-12)
    box = make_obstacle(0, robot_length=0.4, design_length=0.2, subdivisions=1)
    np.testing.assert_allclose(box.mesh.bounding_box.extents, [0.14, 0.14, 0.14], rtol=0.02)
    with pytest.raises(ValueError, match=r"env\.design_length=0"):
        make_cavity(0, robot_length=0.4, design_length=0.0)


def test_float32_stored_limits_count_as_the_limits():
    """A data set stores -0.016 m as float32 (-0.01600000076): it is the limit, not beyond;
    beyond one float32 spacing is still refused."""
    robot = TendonRobot.from_config(OmegaConf.to_container(rao_cfg()))
    stored = np.float32(-0.016).astype(np.float64)
    assert stored < -0.016
    d = np.array([[stored, 0.0, 0.016, 0.0, 0.0, 0.0]])
    sol = robot.solve_displacements(d)
    exact = robot.solve_displacements(np.array([[-0.016, 0.0, 0.016, 0.0, 0.0, 0.0]]))
    torch.testing.assert_close(sol.positions, exact.positions, rtol=0, atol=0)
    cc = robot.constant_curvature(d)
    assert torch.isfinite(cc).all()
    with pytest.raises(ValueError, match=r"displacements\[0, 0\]=.* outside the allowed range"):
        robot.solve_displacements(np.array([[-0.01601, 0, 0, 0, 0, 0]]))
