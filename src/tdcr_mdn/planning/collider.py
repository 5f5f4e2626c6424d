"""Collision tests of many shapes of one body mesh against one environment, asking the
surface only about the parts of a body that may be near it (:class:`BodyCollider`), with
what earlier tests learnt about the environment (:class:`PartMemory`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.validation import body_collisions, body_edges

_SLACK = 1e-6  # m, margin over open3d's float32 distances before a part is called clear


@dataclass
class PartMemory:
    """Facts about one environment, kept between calls of :meth:`BodyCollider.collides`:
    for part ``g`` of body ``b``, the ball of radius ``distance[b, g]`` (``[R, G]`` m; -inf:
    nothing known) about ``centre[b, g]`` (``[R, G, 3]`` m) holds no surface, and its
    centre is free."""

    centre: np.ndarray
    distance: np.ndarray


class BodyCollider:
    """:func:`~tdcr_mdn.planning.validation.body_collisions` for many shapes of one body
    mesh, asking the surface only about the parts of a body that may be near it.

    The mesh is cut once (on a reference shape) into compact parts; each part owns some
    edges and their end vertices. A ball that holds no surface point and whose centre is
    free holds only free points, so a part whose vertices all lie in such a ball, farther
    than the clearance inside it, has no vertex within the clearance and no edge crossing
    (edges are straight). Each part is tried against the ball where it was last seen clear
    (a :class:`PartMemory`, when one is passed), then against its own bounding ball (centre
    the vertices' mean: one distance query and one free-space test of the centre); only
    the parts left go to ``body_collisions``. The answer is ``body_collisions``'s (up to
    open3d's float32 precision, 1 um spare).

    Args:
        faces: ``[F, 3]`` the body mesh's triangles (``robot.body_faces()``).
        reference: ``[V, 3]`` m, one finite shape of the body (cuts the parts).
        part_radius: the parts' target radius on the reference shape, m.
    """

    def __init__(self, faces: Any, reference: Any, part_radius: float = 5e-3) -> None:
        self.edges = body_edges(faces)
        ref = np.asarray(reference, dtype=np.float64)
        if ref.ndim != 2 or ref.shape[1] != 3 or not np.isfinite(ref).all():
            raise ValueError(f"reference: expected a finite [V, 3] shape, got {ref.shape}")
        if not part_radius > 0:
            raise ValueError(f"part_radius={part_radius!r}: must be > 0 (metres)")
        n_v = self.n_vertices = len(ref)
        graph = coo_matrix((np.ones(len(self.edges)), self.edges.T), shape=(n_v, n_v))
        _, component = connected_components(graph, directed=False)
        cut = []
        for c in np.unique(component):
            cut += _bisect(ref, np.flatnonzero(component == c), float(part_radius))
        owner = np.empty(n_v, dtype=np.int64)
        for g, members in enumerate(cut):
            owner[members] = g
        self.parts: list[tuple[np.ndarray, np.ndarray]] = []  # (vertices, local edges)
        for g, members in enumerate(cut):
            own = self.edges[owner[self.edges[:, 0]] == g]
            vertices = np.union1d(members, own.reshape(-1))
            self.parts.append((vertices, np.searchsorted(vertices, own)))
        width = max(len(v) for v, _ in self.parts)
        # padded by repeating a part's vertices: any centre is valid, the radius is unchanged
        self.padded = np.stack([np.resize(v, width) for v, _ in self.parts])  # [G, M]
        self.members = np.concatenate([v for v, _ in self.parts])  # [P] part by part
        self.member_part = np.repeat(np.arange(len(self.parts)), [len(v) for v, _ in self.parts])
        self.first_member = np.cumsum([0] + [len(v) for v, _ in self.parts[:-1]])  # [G]

    def memory(self, n_bodies: int) -> PartMemory:
        """An empty :class:`PartMemory` for ``n_bodies`` bodies (one environment)."""
        shape = (int(n_bodies), len(self.parts))
        return PartMemory(np.full((*shape, 3), np.nan), np.full(shape, -np.inf))

    def collides(
        self,
        env: Environment,
        vertices: Any,
        clearance: float = 0.0,
        *,
        memory: PartMemory | None = None,
        rows: Any = None,
    ) -> np.ndarray:
        """``[B]`` bool, as ``body_collisions(env, vertices, edges, clearance)``.

        Args:
            env: the environment.
            vertices: ``[B, V, 3]`` m, body vertices (NaN rows: unconverged, reported False).
            clearance: margin a vertex keeps from the surface, m.
            memory: what earlier calls learnt about ``env`` (updated in place).
            rows: ``[B]`` the bodies' rows in ``memory`` (default, or without a memory:
                ``0 .. B - 1``); bodies may share a row (a free ball is a fact about the
                environment, whichever body found it).
        """
        v = np.asarray(vertices, dtype=np.float64)
        if v.ndim != 3 or v.shape[1:] != (self.n_vertices, 3):
            raise ValueError(f"vertices: expected shape [B, {self.n_vertices}, 3], got {v.shape}")
        if not clearance >= 0:
            raise ValueError(f"clearance={clearance}: must be >= 0 (metres)")
        if memory is None or rows is None:
            memory = self.memory(len(v)) if memory is None else memory
            rows = np.arange(len(v))
        rows = np.asarray(rows, dtype=np.int64)
        finite = np.isfinite(v).all(axis=(1, 2))
        vf, ids = v[finite], rows[finite]
        # each part's farthest member from the centre of its remembered ball: [B, G] m
        offset = vf[:, self.members] - memory.centre[ids][:, self.member_part]
        with np.errstate(invalid="ignore"):  # NaN centres: nothing known
            spread = np.maximum.reduceat(
                np.sqrt(np.einsum("bpi,bpi->bp", offset, offset)), self.first_member, axis=1
            )
        body, part = np.nonzero(~(memory.distance[ids] - spread > clearance + _SLACK))
        # the rest: each part's own bounding ball, then body_collisions where it is not clear
        pts = vf[body[:, None], self.padded[part]]  # [N, M, 3]
        centre = pts.mean(axis=1)
        distance = env.clearance(centre) if len(centre) else np.zeros(0)
        radius = np.linalg.norm(pts - centre[:, None], axis=-1).max(-1, initial=0.0)
        far = distance > radius + clearance + _SLACK
        blocked = np.zeros_like(far)  # a far part's centre, hence its ball, is not free
        blocked[far] = body_collisions(env, centre[far][:, None], np.zeros((1, 2), np.int64))
        collided = np.zeros(len(vf), dtype=bool)
        collided[body[far & blocked]] = True
        keep = np.flatnonzero(far & ~blocked)
        # one ball per memory slot (bodies may share a row: the facts are the environment's)
        _, first = np.unique(ids[body[keep]] * len(self.parts) + part[keep], return_index=True)
        keep = keep[first]
        memory.centre[ids[body[keep]], part[keep]] = centre[keep]
        memory.distance[ids[body[keep]], part[keep]] = distance[keep]
        for g in np.unique(part[~far]):
            which = body[~far & (part == g)]
            which = which[~collided[which]]
            if which.size:
                members, local = self.parts[g]
                collided[which] |= body_collisions(env, vf[which][:, members], local, clearance)
        out = np.zeros(len(v), dtype=bool)
        out[finite] = collided
        return out


def _bisect(ref: np.ndarray, index: np.ndarray, radius: float) -> list[np.ndarray]:
    """Split vertices ``index`` of ``ref [V, 3]`` at the median of their widest axis until
    every part lies within ``radius`` of its mean (or has at most 4 vertices)."""
    pts = ref[index]
    if len(index) <= 4 or np.linalg.norm(pts - pts.mean(axis=0), axis=1).max() <= radius:
        return [index]
    axis = int(np.argmax(np.ptp(pts, axis=0)))
    order = np.argsort(pts[:, axis], kind="stable")
    half = len(index) // 2
    return _bisect(ref, index[order[:half]], radius) + _bisect(ref, index[order[half:]], radius)
