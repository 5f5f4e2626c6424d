"""The robot config: YAML values, typed schema, validation of non-physical parameters."""

from __future__ import annotations

import json
import math

import pytest
import torch
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from tdcr_mdn.config import build
from tdcr_mdn.robot import Tendon, TendonRobot
from tdcr_mdn.robot.config import RobotSpec, robot_config
from tests.helpers.configs import compose_config
from tests.helpers.robot_configs import ROBOT_YAML, robot_cfg


def test_reference_yaml_values():
    robot = TendonRobot.from_config(OmegaConf.load(ROBOT_YAML))
    assert robot.length == 0.2
    assert robot.backbone_radius == 0.003
    assert robot.youngs_modulus == 91e6
    assert robot.poisson_ratio == 0.3
    assert robot.n_tendons == 4
    assert [t.offset for t in robot.tendons] == [0.008] * 4
    angles = [math.degrees(t.angle) for t in robot.tendons[:3]]
    assert angles == pytest.approx([0.0, 120.0, 240.0])
    assert all(t.is_straight for t in robot.tendons[:3])
    helix = robot.tendons[3]
    assert helix.twist * robot.length / (2 * math.pi) == pytest.approx(1.5)
    lo, hi = robot.displacement_limits
    assert torch.equal(lo, torch.full((4,), -0.010, dtype=torch.float64))
    assert torch.equal(hi, torch.full((4,), 0.040, dtype=torch.float64))
    assert robot.disk_arc_lengths.shape == (9,)
    assert robot.disk_arc_lengths[-1].item() == pytest.approx(0.2)
    assert robot.disk_radius == 0.010
    # every disk sits on a node
    assert torch.allclose(robot.arc_length[robot.disk_node_indices], robot.disk_arc_lengths)
    assert robot.gravity_base.tolist() == pytest.approx([0.0, 0.0, -9.81])
    assert robot.has_load
    assert robot.tension_limit > 0


def test_round_trip_through_dict():
    cfg = robot_config(robot_cfg())
    again = robot_config(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg
    assert TendonRobot.from_config(cfg.to_dict()).config == cfg


def test_direct_construction_matches_interface():
    robot = TendonRobot(
        length=0.2,
        backbone_radius=0.003,
        youngs_modulus=91e6,
        poisson_ratio=0.3,
        tendons=[Tendon(offset=0.008, angle=0.0, twist=0.0)],
        gravity=(0.0, 0.0, 0.0),
    )
    assert not robot.has_load
    assert robot.n_tendons == 1


def test_base_rotation_turns_gravity_into_base_frame():
    horizontal = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # base z = world x
    robot = TendonRobot.from_config(robot_cfg(**{"base.rotation": horizontal}))
    # base x = world -z, so gravity points along base +x
    assert robot.gravity_base.tolist() == pytest.approx([9.81, 0.0, 0.0])


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("length", -0.2, r"length=-0\.2 m: must be > 0"),
        ("length", float("nan"), r"length=nan: must be finite"),
        ("backbone_radius", 0.0, r"backbone_radius=0\.0 m: must be > 0"),
        ("youngs_modulus", -1.0, r"youngs_modulus=-1\.0 Pa: must be > 0"),
        ("poisson_ratio", 0.5, r"poisson_ratio=0\.5: must be in \(-1, 0\.5\)"),
        ("poisson_ratio", -1.0, r"poisson_ratio=-1\.0: must be in \(-1, 0\.5\)"),
        ("density", -5.0, r"density=-5\.0 kg/m\^3: must be >= 0"),
        ("disks.radius", 0.002, r"disks\.radius=0\.002 m: must exceed backbone_radius"),
        ("disks.mass", -1e-3, r"disks\.mass=-0\.001 kg: must be >= 0"),
        ("tension_limit", 0.0, r"tension_limit=0\.0 N: must be > 0"),
        ("displacement_limits", [0.04, -0.01], r"need low < high"),
        ("n_nodes", 1, r"n_nodes=1: must be >= 2"),
        ("n_nodes", 5, r"n_nodes=5: need at least 10 nodes"),
        ("gravity", [0.0, 9.81], r"gravity=.*expected 3 numbers"),
        ("base.rotation", [[1, 0, 0], [0, 1, 0], [0, 0, -1]], r"must be a rotation matrix"),
        ("solver.tolerance", 0.5, r"solver\.tolerance=0\.5: must be in"),
        ("colour", "red", r"unknown keys \['colour'\]"),
    ],
)
def test_non_physical_config_raises(key, value, match):
    cfg = robot_cfg(**{key: value})
    with pytest.raises((ValueError, TypeError), match=match):
        TendonRobot.from_config(cfg)


@pytest.mark.parametrize(
    ("tendon", "match"),
    [
        ({"offset": -0.008}, r"Tendon\.offset=-0\.008 m: must be > 0"),
        ({"offset": 0.012}, r"tendons\[0\]\.offset=0\.012 m: must be inside the disks"),
        ({"offset": 0.008, "angle": 0.0, "angle_deg": 0.0}, r"either 'angle'"),
        ({"angle_deg": 0.0}, r"missing 'offset'"),
        ({"offset": 0.008, "twist": float("inf")}, r"Tendon\.twist=inf: must be finite"),
    ],
)
def test_bad_tendon_raises(tendon, match):
    cfg = robot_cfg()
    cfg.tendons[0] = tendon
    with pytest.raises((ValueError, TypeError), match=match):
        TendonRobot.from_config(cfg)


def test_composed_robot_is_the_yaml_robot():
    composed = compose_config("demo").robot
    assert TendonRobot.from_config(composed).config == robot_config(robot_cfg())
    # the schema fills in the keys the file leaves out
    assert composed.disks.arc_lengths is None and composed.tendons[0].angle is None
    spec = build(RobotSpec, composed, field="robot")
    assert isinstance(spec.tendons, tuple) and spec.to_config() == robot_config(composed)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("n_nodes", "many", r"robot\.n_nodes: .*'many'"),
        ("solver.max_iterations", 2.5, r"robot\.solver\.max_iterations: .*2\.5"),
        ("gravity", [0.0, "down", -9.81], r"robot\.gravity\[1\]: .*'down'"),
        ("disks.colour", "red", r"robot\.disks: unknown keys \['colour'\]"),
        ("base.origin", [0, 0, 0], r"robot\.base: unknown keys \['origin'\]"),
        ("mesh.rings", 3, r"robot\.mesh: unknown keys \['rings'\]"),
    ],
)
def test_schema_names_the_key_and_the_field(key, value, match):
    with pytest.raises(ValueError, match=match):
        TendonRobot.from_config(robot_cfg(**{key: value}))


def test_schema_names_a_misspelt_tendon_key():
    cfg = robot_cfg()
    cfg.tendons[2] = {"offset": 0.008, "angle_degree": 240.0}
    with pytest.raises(ValueError, match=r"robot\.tendons\[2\]: unknown keys \['angle_degree'\]"):
        TendonRobot.from_config(cfg)


def test_composing_a_misspelt_key_fails_naming_it():
    with pytest.raises(ConfigCompositionException, match=r"robot\.youngs_modulus"):
        compose_config("demo", "robot.youngs_modulus=stiff")
    with pytest.raises(ConfigCompositionException, match=r"robot\.lenght"):
        compose_config("demo", "robot.lenght=0.3")


def test_group_file_read_without_composing():
    """A file loaded with OmegaConf.load still holds its defaults list: it is ignored."""
    raw = OmegaConf.load(ROBOT_YAML)
    assert "defaults" in raw
    assert robot_config(raw) == robot_config(robot_cfg())
