"""The robot's body as a triangle mesh: backbone tube plus separator disks.

The topology (faces) is fixed for a robot; only the vertices move with the shape, so a
batch of shapes is one ``[B, V, 3]`` array computed without Python loops over shapes or
nodes. Every piece (the tube, each disk) is a closed, consistently wound, outward-facing
surface; the pieces overlap where the disks sit on the tube.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from tdcr_mdn.robot.lie import magnus_partial, se3_exp


class BodyMesh:
    """Fixed-topology mesh of the tube and disks.

    Args:
        n_nodes: backbone nodes S.
        backbone_radius: tube radius, m.
        disk_node_indices: node of each disk.
        disk_radius: m.
        disk_thickness: m.
        circle_vertices: vertices per cross-section circle.
        rings_per_segment: tube rings per solver segment (>= 1); the extra rings are placed
            with the solver's own strain interpolation (the exact shape between nodes).
    """

    def __init__(
        self,
        n_nodes: int,
        backbone_radius: float,
        disk_node_indices: np.ndarray,
        disk_radius: float,
        disk_thickness: float,
        circle_vertices: int = 16,
        rings_per_segment: int = 1,
    ) -> None:
        if circle_vertices < 3:
            raise ValueError(f"circle_vertices={circle_vertices!r}: must be >= 3")
        if rings_per_segment < 1:
            raise ValueError(f"rings_per_segment={rings_per_segment!r}: must be >= 1")
        self.n_nodes = n_nodes
        self.backbone_radius = backbone_radius
        self.disk_nodes = np.asarray(disk_node_indices, dtype=np.int64)
        self.disk_radius = disk_radius
        self.disk_thickness = disk_thickness
        self.n_circle = circle_vertices
        self.sub = rings_per_segment
        self.n_rings = (n_nodes - 1) * rings_per_segment + 1
        phi = 2.0 * math.pi * np.arange(circle_vertices) / circle_vertices
        self.circle = np.stack((np.cos(phi), np.sin(phi), np.zeros_like(phi)), -1)  # [n, 3]
        self.faces = self._faces()

    @property
    def n_vertices(self) -> int:
        n = self.n_circle
        return self.n_rings * n + 2 + self.disk_nodes.size * (2 * n + 2)

    def _faces(self) -> np.ndarray:
        n = self.n_circle
        j = np.arange(n)
        jn = (j + 1) % n

        def cylinder(first_ring: int, n_rings: int, cap0: int, cap1: int) -> np.ndarray:
            """Side quads between consecutive rings plus the two end fans (outward)."""
            faces = []
            for k in range(n_rings - 1):
                a = first_ring + k * n
                b = a + n
                faces.append(np.stack((a + j, a + jn, b + jn), -1))
                faces.append(np.stack((a + j, b + jn, b + j), -1))
            last = first_ring + (n_rings - 1) * n
            faces.append(np.stack((np.full(n, cap0), first_ring + jn, first_ring + j), -1))
            faces.append(np.stack((np.full(n, cap1), last + j, last + jn), -1))
            return np.concatenate(faces)

        tube_rings = self.n_rings * n
        out = [cylinder(0, self.n_rings, tube_rings, tube_rings + 1)]
        start = tube_rings + 2
        for _ in range(self.disk_nodes.size):
            out.append(cylinder(start, 2, start + 2 * n, start + 2 * n + 1))
            start += 2 * n + 2
        return np.concatenate(out).astype(np.int64)

    def ring_poses(
        self,
        positions: torch.Tensor,
        rotations: torch.Tensor,
        strains: torch.Tensor | None,
        arc_length: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Tube ring poses ``[B, n_rings, 3]``, ``[B, n_rings, 3, 3]``."""
        if self.sub == 1:
            return positions, rotations
        B, S = positions.shape[:2]
        K = S - 1
        h = (arc_length[1:] - arc_length[:-1]).to(positions.dtype)  # [K]
        frac = torch.arange(1, self.sub, dtype=positions.dtype) / self.sub  # [m - 1]
        x = strains.reshape(B, K, 2, 6)
        t = h[:, None] * frac  # [K, m - 1]
        om = magnus_partial(x[:, :, None, 0], x[:, :, None, 1], h[:, None], t)  # [B,K,m-1,6]
        dR, dp = se3_exp(om)
        Rk = rotations[:, :-1, None]
        R_mid = Rk @ dR
        p_mid = positions[:, :-1, None] + (Rk @ dp[..., None])[..., 0]
        R_all = torch.cat((rotations[:, :-1, None], R_mid), 2).reshape(B, K * self.sub, 3, 3)
        p_all = torch.cat((positions[:, :-1, None], p_mid), 2).reshape(B, K * self.sub, 3)
        R_all = torch.cat((R_all, rotations[:, -1:]), 1)
        p_all = torch.cat((p_all, positions[:, -1:]), 1)
        return p_all, R_all

    def vertices(
        self,
        positions: torch.Tensor,
        rotations: torch.Tensor,
        strains: torch.Tensor | None,
        arc_length: torch.Tensor,
    ) -> np.ndarray:
        """``[B, V, 3]`` m (float64) for node poses ``[B, S, 3]``, ``[B, S, 3, 3]``."""
        with torch.no_grad():
            p_r, R_r = self.ring_poses(positions, rotations, strains, arc_length)
            B = p_r.shape[0]
            dtype = p_r.dtype
            circle = torch.as_tensor(self.circle, dtype=dtype)  # [n, 3] body frame
            # ring vertices: p + R (r cos phi, r sin phi, 0) = p + r (cos phi R_x + sin phi R_y)
            tube = p_r[:, :, None, :] + self.backbone_radius * torch.matmul(
                circle[:, :2], R_r[..., :2].transpose(-1, -2)
            )  # [B, rings, n, 3]
            parts = [tube.reshape(B, -1, 3), p_r[:, :1], p_r[:, -1:]]
            if self.disk_nodes.size:
                idx = torch.from_numpy(self.disk_nodes)
                pos = positions[:, idx]  # [B, D, 3]
                rot = rotations[:, idx]  # [B, D, 3, 3]
                D = self.disk_nodes.size
                half = 0.5 * self.disk_thickness * rot[..., 2]  # [B, D, 3]
                ring = self.disk_radius * torch.matmul(
                    circle[:, :2], rot[..., :2].transpose(-1, -2)
                )
                centre = pos[:, :, None]
                bottom = centre - half[:, :, None] + ring
                top = centre + half[:, :, None] + ring
                caps = torch.stack((pos - half, pos + half), 2)  # [B, D, 2, 3]
                disks = torch.cat((bottom, top, caps), 2)
                parts.append(disks.reshape(B, D * (2 * self.n_circle + 2), 3))
            return torch.cat(parts, 1).cpu().numpy()
