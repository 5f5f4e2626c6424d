"""Depth cameras: ray-cast a triangle mesh, add range-dependent noise, clean up with open3d.

Each camera is a pinhole (OpenCV convention: x right, y down, z forward) placed in the robot
base frame. A pixel measures the depth ``z`` (along the optical axis) of the first surface its
ray hits, so self-occlusion is exact. Stereo depth noise grows with the square of range,
``sigma(z) = k z^2`` (k in 1/m), applied along the ray. Optional flying pixels: at depth edges a
fraction of pixels report a depth part-way towards the background, as real stereo matchers do.
Clean-up follows the usual pipeline (``tdcr_mdn.data.cleaning``, shared with the capture
importer): crop to the workspace box, voxel down-sampling, statistical outlier removal.
Everything is in metres, base frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d

from tdcr_mdn.data.cleaning import CLEANUP_KEYS, clean_points


def _vec3(name: str, value: Sequence[float]) -> tuple[float, ...]:
    v = tuple(float(x) for x in value)
    if len(v) != 3 or not np.isfinite(v).all():
        raise ValueError(f"{name}={list(value)}: expected three finite numbers (m)")
    return v


@dataclass
class CameraConfig:
    """One depth camera (lengths in m, angles in degrees, sizes in pixels).

    Attributes:
        name: label.
        position: optical centre in the robot base frame [3] m.
        look_at: a point on the optical axis [3] m.
        up: world direction that appears upwards in the image [3] (not parallel to the axis).
        width, height: image size (px).
        fov_deg: (horizontal, vertical) field of view; used when ``intrinsics`` is empty.
        intrinsics: (fx, fy, cx, cy) in px, overriding ``fov_deg`` when given.
        min_range, max_range: depths outside [min, max] m are not reported (no return).
    """

    name: str
    position: tuple[float, ...]
    look_at: tuple[float, ...]
    up: tuple[float, ...] = (0.0, 0.0, 1.0)
    width: int = 424
    height: int = 240
    fov_deg: tuple[float, ...] = (87.0, 58.0)
    intrinsics: tuple[float, ...] = ()
    min_range: float = 0.07
    max_range: float = 0.5

    def __post_init__(self) -> None:
        for key in ("position", "look_at", "up"):
            object.__setattr__(self, key, _vec3(f"camera {self.name}.{key}", getattr(self, key)))
        if int(self.width) < 1 or int(self.height) < 1:
            raise ValueError(f"camera {self.name}: width/height {self.width}x{self.height} < 1 px")
        fov = tuple(float(v) for v in self.fov_deg)
        if len(fov) != 2 or not all(0 < f < 180 for f in fov):
            raise ValueError(f"camera {self.name}.fov_deg={list(fov)}: two angles in (0, 180) deg")
        object.__setattr__(self, "fov_deg", fov)
        intr = tuple(float(v) for v in self.intrinsics)
        if intr and (len(intr) != 4 or intr[0] <= 0 or intr[1] <= 0):
            raise ValueError(f"camera {self.name}.intrinsics={list(intr)}: (fx>0, fy>0, cx, cy) px")
        object.__setattr__(self, "intrinsics", intr)
        if not 0 < self.min_range < self.max_range:
            raise ValueError(
                f"camera {self.name}: range [{self.min_range}, {self.max_range}] m must satisfy "
                "0 < min_range < max_range"
            )


@dataclass
class SensorConfig:
    """A set of depth cameras and the point-cloud clean-up (lengths in m); the schema of
    ``conf/sensor/*.yaml`` (registered as ``sensor/schema``).

    Attributes:
        cameras: the cameras.
        noise_k: depth noise ``sigma(z) = noise_k z^2`` (1/m); 0 = noise-free.
        flying_pixel_prob: probability that a pixel on a depth edge becomes a flying pixel.
        flying_pixel_edge: depth jump to a 4-neighbour (m) that marks an edge.
        flying_pixel_max_jump: largest distance a flying pixel moves towards the background (m).
        crop_min, crop_max: workspace box in the base frame (m); points outside are dropped.
        voxel_size: voxel down-sampling edge (m); 0 = off.
        outlier_neighbors: neighbours of the statistical outlier removal; 0 = off.
        outlier_std_ratio: points farther than mean + ratio * std of the neighbour distance go.
    """

    cameras: tuple[CameraConfig, ...]
    noise_k: float = 0.008
    flying_pixel_prob: float = 0.0
    flying_pixel_edge: float = 0.01
    flying_pixel_max_jump: float = 0.03
    crop_min: tuple[float, ...] = (-0.3, -0.3, -0.3)
    crop_max: tuple[float, ...] = (0.3, 0.3, 0.3)
    voxel_size: float = 0.002
    outlier_neighbors: int = 16
    outlier_std_ratio: float = 2.5

    def __post_init__(self) -> None:
        self.cameras = tuple(self.cameras)
        if not self.cameras:
            raise ValueError("sensor.cameras is empty: give at least one camera")
        for key in ("crop_min", "crop_max"):
            object.__setattr__(self, key, _vec3(f"sensor.{key}", getattr(self, key)))
        if not all(lo < hi for lo, hi in zip(self.crop_min, self.crop_max, strict=True)):
            raise ValueError(
                f"sensor.crop_min={self.crop_min} must be below crop_max={self.crop_max}"
            )
        for key in ("noise_k", "flying_pixel_edge", "flying_pixel_max_jump", "voxel_size"):
            value = float(getattr(self, key))
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"sensor.{key}={value}: must be finite and >= 0")
        if not 0 <= self.flying_pixel_prob <= 1:
            raise ValueError(
                f"sensor.flying_pixel_prob={self.flying_pixel_prob}: must be in [0, 1]"
            )
        if self.outlier_neighbors < 0 or self.outlier_std_ratio <= 0:
            raise ValueError(
                f"sensor.outlier_neighbors={self.outlier_neighbors} (>= 0), outlier_std_ratio="
                f"{self.outlier_std_ratio} (> 0)"
            )

    @property
    def cleanup(self) -> dict[str, Any]:
        """The clean-up settings as keyword arguments of ``tdcr_mdn.data.cleaning.clean_points``."""
        return {key: getattr(self, key) for key in CLEANUP_KEYS}


class DepthCamera:
    """A pinhole depth camera; see ``CameraConfig``."""

    def __init__(self, config: CameraConfig) -> None:
        self.config = config
        w, h = int(config.width), int(config.height)
        if config.intrinsics:
            fx, fy, cx, cy = config.intrinsics
        else:
            fx = 0.5 * w / np.tan(np.radians(config.fov_deg[0]) / 2)
            fy = 0.5 * h / np.tan(np.radians(config.fov_deg[1]) / 2)
            cx, cy = (w - 1) / 2, (h - 1) / 2
        self.intrinsic = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
        pos = np.asarray(config.position)
        forward = np.asarray(config.look_at) - pos
        if np.linalg.norm(forward) < 1e-9:
            raise ValueError(f"camera {config.name}: look_at equals position")
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, np.asarray(config.up))
        if np.linalg.norm(x) < 1e-9:
            raise ValueError(f"camera {config.name}: up {config.up} is parallel to the view axis")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        self.position = pos
        self.rotation = np.stack([x, y, z], axis=1)  # base_from_camera, columns = camera axes
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)  # z = 1
        self._rays_z1 = rays_cam @ self.rotation.T  # [H, W, 3] base frame, unit depth

    @property
    def shape(self) -> tuple[int, int]:
        """Image size (height, width) px."""
        return self._rays_z1.shape[:2]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates ``[n, 2]`` (u, v) and depth ``[n]`` m of base-frame points [n, 3]."""
        cam = (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (cam[:, :2] / z[:, None]) * np.diag(self.intrinsic)[:2] + self.intrinsic[:2, 2]
        return uv, z

    def window(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel window (v0, v1, u0, u1) that can see the box [lo, hi] m, or None if none can.

        Rays outside the projection of the box's corners cannot hit anything inside it, so
        casting only this window is exact and much cheaper than the full image.
        """
        corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                            for c in (lo[2], hi[2])])  # fmt: skip
        uv, z = self.project(corners)
        h, w = self.shape
        if (z <= 1e-6).any():
            if (z <= 1e-6).all():
                return None
            return 0, h, 0, w
        u0 = max(int(np.floor(uv[:, 0].min())) - 1, 0)
        u1 = min(int(np.ceil(uv[:, 0].max())) + 2, w)
        v0 = max(int(np.floor(uv[:, 1].min())) - 1, 0)
        v1 = min(int(np.ceil(uv[:, 1].max())) + 2, h)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1

    def depth(
        self, scene: o3d.t.geometry.RaycastingScene, window: tuple[int, int, int, int]
    ) -> np.ndarray:
        """Noise-free depth ``[h, w]`` m of the pixel window (``inf`` where nothing is hit)."""
        v0, v1, u0, u1 = window
        dirs = self._rays_z1[v0:v1, u0:u1]
        norm = np.linalg.norm(dirs, axis=-1)
        rays = np.concatenate(
            [np.broadcast_to(self.position, dirs.shape), dirs / norm[..., None]], axis=-1
        ).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays.reshape(-1, 6)))["t_hit"].numpy()
        return t.reshape(norm.shape).astype(np.float64) / norm  # ray length -> depth z

    def points(self, depth: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
        """Back-project a depth window [h, w] m to base-frame points [n, 3] (finite pixels)."""
        v0, v1, u0, u1 = window
        valid = np.isfinite(depth)
        return self.position + self._rays_z1[v0:v1, u0:u1][valid] * depth[valid][:, None]


def _flying_pixels(depth: np.ndarray, config: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """Move a random fraction of edge pixels part-way towards the background (depth [h, w] m)."""
    padded = np.pad(depth, 1, constant_values=np.inf)
    neighbours = np.stack(
        [padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]], axis=0
    )
    hit = np.isfinite(depth)
    jump = np.full(depth.shape, config.flying_pixel_max_jump)
    jump[hit] = np.minimum(np.max(neighbours, axis=0)[hit] - depth[hit], jump[hit])
    edge = hit & (jump > config.flying_pixel_edge)
    draw = rng.random(depth.shape)
    frac = rng.random(depth.shape)
    fly = edge & (draw < config.flying_pixel_prob)
    out = depth.copy()
    out[fly] += frac[fly] * jump[fly]
    return out


class DepthSensor:
    """The camera rig of ``SensorConfig``: capture a mesh, return a cleaned base-frame cloud."""

    def __init__(self, config: SensorConfig) -> None:
        self.config = config
        self.cameras = [DepthCamera(c) for c in config.cameras]

    def raw_capture(
        self, vertices: np.ndarray, faces: np.ndarray, rng: np.random.Generator
    ) -> list[np.ndarray]:
        """Noisy points of each camera before clean-up: list of ``[n_c, 3]`` m (base frame).

        Args:
            vertices: ``[V, 3]`` m mesh vertices (base frame).
            faces: ``[F, 3]`` vertex indices.
            rng: draws the depth noise and the flying pixels.
        """
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(
                f"vertices {vertices.shape} / faces {faces.shape}: need [V, 3] / [F, 3]"
            )
        if not np.isfinite(vertices).all():
            raise ValueError("mesh vertices contain NaN or infinite values")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError(f"faces index vertices outside [0, {len(vertices) - 1}]")
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(vertices.astype(np.float32)),
            o3d.core.Tensor(faces.astype(np.uint32)),
        )
        lo, hi = vertices.min(axis=0) - 1e-3, vertices.max(axis=0) + 1e-3
        clouds = []
        for cam in self.cameras:
            window = cam.window(lo, hi)
            if window is None:
                clouds.append(np.zeros((0, 3)))
                continue
            z = cam.depth(scene, window)
            z[(z < cam.config.min_range) | (z > cam.config.max_range)] = np.inf
            if self.config.flying_pixel_prob > 0:
                z = _flying_pixels(z, self.config, rng)
            if self.config.noise_k > 0:
                noise = rng.standard_normal(z.shape)
                hit = np.isfinite(z)
                z[hit] += self.config.noise_k * z[hit] ** 2 * noise[hit]
            clouds.append(cam.points(z, window))
        return clouds

    def clean(self, points: np.ndarray) -> np.ndarray:
        """Crop to the workspace, voxel down-sample, remove statistical outliers: ``[n, 3]`` m."""
        return clean_points(points, **self.config.cleanup)

    def capture(
        self, vertices: np.ndarray, faces: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Cleaned union of all cameras' points ``[n, 3]`` m (base frame) of a mesh.

        ``vertices`` [V, 3] m and ``faces`` [F, 3] as in ``raw_capture``.
        """
        return self.clean(np.concatenate(self.raw_capture(vertices, faces, rng), axis=0))
