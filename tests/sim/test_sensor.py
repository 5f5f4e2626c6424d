"""Depth cameras: known surfaces are recovered within the noise model; occlusion is real."""

from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d
import pytest
import trimesh
from hydra.errors import ConfigCompositionException

from tdcr_mdn.config import build
from tdcr_mdn.data.cleaning import clean_points
from tdcr_mdn.sim.sensor import CameraConfig, DepthCamera, DepthSensor, SensorConfig
from tests.helpers.configs import compose_config

CAM = CameraConfig(name="c", position=(0.3, 0.0, 0.1), look_at=(0.0, 0.0, 0.1), up=(0, 1, 0))
OPPOSITE = dataclasses.replace(CAM, name="o", position=(-0.3, 0.0, 0.1))
RAW = {"voxel_size": 0.0, "outlier_neighbors": 0}  # no clean-up: test the measurement itself


def _sensor(cameras=(CAM,), **kwargs) -> DepthSensor:
    return DepthSensor(SensorConfig(cameras=tuple(cameras), **{**RAW, **kwargs}))


def _points(sensor: DepthSensor, mesh: trimesh.Trimesh, seed: int = 0) -> np.ndarray:
    return np.concatenate(
        sensor.raw_capture(mesh.vertices, mesh.faces, np.random.default_rng(seed))
    )


def _plane(normal: np.ndarray, point: np.ndarray, size: float = 0.2) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(size, size, 1e-4))
    z = np.array([0.0, 0.0, 1.0])
    box.apply_transform(trimesh.geometry.align_vectors(z, normal))
    box.apply_translation(point)
    return box


def _normalised_depth_residual(points: np.ndarray, cam: CameraConfig, n, p0, k: float):
    """Residual along the normal divided by what sigma(z) = k z^2 predicts for each pixel."""
    camera = DepthCamera(cam)
    offset = points - camera.position
    z = offset @ camera.rotation[:, 2]
    ray_z1 = offset / z[:, None]  # the pixel's ray scaled to unit depth
    return ((points - p0) @ n) / (np.abs(ray_z1 @ n) * k * z**2)


def test_tilted_plane_recovered_within_noise_model() -> None:
    n = np.array([1.0, 0.3, -0.2])
    n /= np.linalg.norm(n)
    p0 = np.array([0.0, 0.01, 0.1])
    mesh = _plane(n, p0 - 5e-5 * n)  # front face of the thin box lies on the plane
    exact = _points(_sensor(noise_k=0.0), mesh)
    assert len(exact) > 5000
    np.testing.assert_allclose((exact - p0) @ n, 0.0, atol=2e-6)  # float32 ray casting
    noisy = _points(_sensor(noise_k=0.008), mesh)
    r = _normalised_depth_residual(noisy, CAM, n, p0, 0.008)
    assert abs(r.mean()) < 0.05 and abs(r.std() - 1.0) < 0.03
    centred = noisy - noisy.mean(axis=0)
    fitted = np.linalg.svd(centred, full_matrices=False)[2][2]
    assert np.degrees(np.arccos(abs(fitted @ n))) < 0.2
    depth = (noisy - CAM.position) @ DepthCamera(CAM).rotation[:, 2]
    assert 0.7e-3 < 0.008 * np.sqrt(np.mean(depth**4)) < 1.0e-3  # ~0.8 mm RMS at ~0.3 m


def test_cylinder_recovered_within_noise_model() -> None:
    radius, centre = 0.02, np.array([0.0, 0.02, 0.1])
    mesh = trimesh.creation.cylinder(radius=radius, height=0.15, sections=512)
    mesh.apply_translation(centre)
    for k, tol in ((0.0, 5e-6), (0.008, 1e-4)):
        points = _points(_sensor(cameras=(CAM, OPPOSITE), noise_k=k), mesh)
        side = np.abs(points[:, 2] - centre[2]) < 0.07  # leave out the end caps
        dist = np.linalg.norm(points[side, :2] - centre[:2], axis=1)
        assert abs(dist.mean() - radius) < tol
        if k:
            depth = np.abs(points[side, 0])  # both cameras look along x from |x| = 0.3
            predicted = k * np.sqrt(np.mean((0.3 - depth) ** 4))
            assert 0.5 * predicted < dist.std() < 1.2 * predicted  # radial share of the noise
    # Two opposite cameras see both sides of the cylinder.
    assert (points[:, 0] > 0.01).sum() > 100 and (points[:, 0] < -0.01).sum() > 100


def test_hidden_point_is_not_seen() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.01)
    sphere.apply_translation([0.0, 0.0, 0.1])
    wall = _plane(np.array([1.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.1]), size=0.08)
    scene = trimesh.util.concatenate([sphere, wall])

    def near_sphere(points: np.ndarray) -> int:
        return int((np.linalg.norm(points - [0.0, 0.0, 0.1], axis=1) < 0.013).sum())

    assert near_sphere(_points(_sensor(noise_k=0.0), sphere)) > 50  # visible on its own
    assert near_sphere(_points(_sensor(noise_k=0.0), scene)) == 0  # hidden behind the wall
    assert near_sphere(_points(_sensor(cameras=(OPPOSITE,), noise_k=0.0), scene)) > 50


def test_window_casting_equals_full_image_and_range_gate() -> None:
    mesh = trimesh.creation.cylinder(radius=0.005, height=0.2)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1, 0, 0]))
    mesh.apply_translation([0.02, 0.0, 0.1])
    sensor = _sensor(noise_k=0.0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    camera = sensor.cameras[0]
    h, w = camera.shape
    full = camera.depth(scene, (0, h, 0, w))
    window = camera.window(mesh.vertices.min(0) - 1e-3, mesh.vertices.max(0) + 1e-3)
    assert (window[1] - window[0]) * (window[3] - window[2]) < h * w / 4
    v0, v1, u0, u1 = window
    inside = np.full_like(full, np.inf)
    inside[v0:v1, u0:u1] = camera.depth(scene, window)
    np.testing.assert_array_equal(inside, full)
    near = _sensor(cameras=(dataclasses.replace(CAM, max_range=0.27),), noise_k=0.0)
    assert np.all(np.abs(_points(near, mesh)[:, 0] - 0.3) <= 0.27 + 1e-6)


def test_clean_up_crops_voxelises_and_drops_flying_pixels() -> None:
    mesh = _plane(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.1]), size=0.05)
    config = SensorConfig(
        cameras=(CAM,),
        noise_k=0.0,
        flying_pixel_prob=0.2,
        crop_min=(-0.1, -0.1, 0.0),
        crop_max=(0.1, 0.1, 0.11),
        voxel_size=0.002,
    )
    sensor = DepthSensor(config)
    raw = np.concatenate(sensor.raw_capture(mesh.vertices, mesh.faces, np.random.default_rng(0)))
    flying = np.abs(raw[:, 0]) > 0.002
    assert flying.sum() > 15  # some of the plane's rim flies towards the background
    clean = sensor.clean(raw)
    assert clean[:, 2].max() <= 0.11 and len(clean) < 0.5 * len(raw)
    assert (np.abs(clean[:, 0]) > 0.002).sum() < 0.4 * flying.sum()
    again = sensor.capture(mesh.vertices, mesh.faces, np.random.default_rng(0))
    np.testing.assert_array_equal(again, clean)  # deterministic for a seed


def test_shipped_config_and_validation() -> None:
    config = build(SensorConfig, compose_config("simulate").sensor, field="sensor")
    assert len(config.cameras) == 2 and config.cameras[0].fov_deg == (87.0, 58.0)
    cam = DepthCamera(config.cameras[0])
    assert np.isclose(cam.rotation[:, 2] @ [-1, 0, 0], 1.0)  # looks at the robot's axis
    with pytest.raises(ValueError, match="parallel to the view axis"):
        DepthCamera(dataclasses.replace(CAM, up=(1.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"unknown keys \['fov'\]"):
        build(
            SensorConfig,
            {"cameras": [{"name": "x", "position": [0, 0, 0], "fov": 1}]},
            field="sensor",
        )
    with pytest.raises(ValueError, match="min_range < max_range"):
        dataclasses.replace(CAM, min_range=0.6)
    with pytest.raises(ValueError, match="flying_pixel_prob"):
        SensorConfig(cameras=(CAM,), flying_pixel_prob=2.0)
    with pytest.raises(ValueError, match="faces index vertices"):
        _sensor().raw_capture(np.zeros((3, 3)), np.array([[0, 1, 5]]), np.random.default_rng(0))


def test_schema_names_the_key_and_the_field() -> None:
    camera = {"name": "x", "position": [0.3, 0, 0], "look_at": [0, 0, 0]}
    with pytest.raises(ValueError, match=r"sensor\.cameras\[0\]: unknown keys \['fov'\]"):
        build(SensorConfig, {"cameras": [{**camera, "fov": 1}]}, field="sensor")
    with pytest.raises(ValueError, match=r"sensor\.cameras\[0\]\.width: .*'wide'"):
        build(SensorConfig, {"cameras": [{**camera, "width": "wide"}]}, field="sensor")
    with pytest.raises(ValueError, match=r"sensor\.voxel_size: .*'fine'"):
        build(SensorConfig, {"cameras": [camera], "voxel_size": "fine"}, field="sensor")
    with pytest.raises(ValueError, match=r"sensor\.cameras: missing value"):
        build(SensorConfig, {}, field="sensor")
    with pytest.raises(ConfigCompositionException, match=r"sensor\.voxel"):
        compose_config("simulate", "sensor.voxel=0.01")
    config = build(SensorConfig, {"cameras": [camera]}, field="sensor")
    assert isinstance(config.cameras, tuple) and config.cameras[0].position == (0.3, 0.0, 0.0)


def test_sensor_clean_up_is_the_data_layers() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.4, 0.4, (3000, 3))
    config = SensorConfig(cameras=(CAM,), voxel_size=0.05, outlier_neighbors=8)
    np.testing.assert_array_equal(
        DepthSensor(config).clean(points), clean_points(points, **config.cleanup)
    )
    inside = clean_points(points, **{**config.cleanup, "voxel_size": 0.0, "outlier_neighbors": 0})
    assert np.all(np.abs(inside) <= 0.3)
