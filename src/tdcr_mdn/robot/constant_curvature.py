"""Classical constant-curvature model with tendon-displacement input (the baseline).

Assumptions: the backbone is one circular arc with curvature ``(kx, ky)`` per unit reference
length and axial strain ``eps`` (no shear, no torsion, no gravity, no external load); its
energy is ``L/2 (EA eps^2 + EI (kx^2 + ky^2))``. A straight tendon at angle ``phi`` then has
the exact length ``L (1 + eps + delta (kx sin phi - ky cos phi))``. Each tendon is an
inextensible string of length ``rest_length - d``: a slack tendon (path shorter than that)
carries no tension. The arc is the minimum-energy one satisfying all tendon constraints
(a strictly convex quadratic programme in three unknowns whose multipliers are the
tensions), solved exactly by enumerating the active sets; with ``EA -> inf`` this is the
textbook inextensible constant-curvature kinematics.

Helical tendons are not part of the classical model and are left out (reported slack,
tension 0; their displacement has no effect): pulling one mostly twists the backbone and
bends it along the helix, which no single arc represents (a first-order arc model of the
helix made the tip error over the displacement range ten times larger than leaving it out).

With only straight tendons and no load the model coincides with the Cosserat solution:
the tendon tangents stay on the body z axis, so shear and torsion vanish and the strains
are constant.

A robot whose tendons end at different arc lengths has several segments (the stretches
between consecutive distinct tendon ends, and a last unloaded one when no tendon reaches
the tip): the model is then piecewise constant curvature, one arc ``(eps_j, kx_j, ky_j)``
per segment of reference length ``l_j``, a tendon's length summed over the segments it
runs through, the energy over all segments. The programme is the same with ``3 M``
unknowns, and it still coincides with the Cosserat solution for straight tendons without
load (the strains are constant on every segment).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import torch

from tdcr_mdn.robot.lie import se3_exp
from tdcr_mdn.robot.routing import Tendon, segment_bounds

_DTYPE = torch.float64


@dataclass
class ConstantCurvatureSolution:
    """Arc of each configuration.

    Attributes:
        positions: ``[B, S, 3]`` m at the robot's node arc lengths, base frame.
        rotations: ``[B, S, 3, 3]``.
        curvature: ``[B, 2]`` 1/m, ``(kx, ky)`` per unit reference length of the base
            segment (the only one when every tendon runs to the tip).
        axial_strain: ``[B]``, of the base segment.
        tensions: ``[B, T]`` N (Lagrange multipliers of the tendon constraints).
        segment_curvature: ``[B, M, 2]`` 1/m, every segment's curvature.
        segment_axial_strain: ``[B, M]``.
        segment_bounds: ``[M + 1]`` m, the segments' arc lengths from the base to the tip.
    """

    positions: torch.Tensor
    rotations: torch.Tensor
    curvature: torch.Tensor
    axial_strain: torch.Tensor
    tensions: torch.Tensor
    segment_curvature: torch.Tensor
    segment_axial_strain: torch.Tensor
    segment_bounds: torch.Tensor


def arc_poses(
    curvature: torch.Tensor, arc_length: torch.Tensor, axial_strain: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Poses along constant-curvature arcs leaving the base along +z.

    Args:
        curvature: ``[B, 2]`` 1/m, ``(kx, ky)`` about the body x and y axes per unit
            reference length (the arc bends towards ``(ky, -kx)``).
        arc_length: ``[S]`` or ``[B, S]`` m, reference arc lengths.
        axial_strain: ``[B]`` or None (inextensible).

    Returns:
        ``(R [B, S, 3, 3], p [B, S, 3] m)``: the exact exponential of the constant twist.
    """
    kx, ky = curvature.unbind(-1)
    zero = torch.zeros_like(kx)
    stretch = 1.0 + (zero if axial_strain is None else axial_strain)
    twist = torch.stack((zero, zero, stretch, kx, ky, zero), -1)  # [B, 6]
    s = arc_length if arc_length.dim() == 2 else arc_length[None, :]
    return se3_exp(s[..., None] * twist[:, None, :])


def bending_arcs(
    bending_angle: np.ndarray, direction: np.ndarray, arc_length: np.ndarray, length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Inextensible arcs of length ``length`` bent by ``bending_angle [B]`` rad (tip angle)
    towards ``direction [B]`` rad in the base's x-y plane, sampled at ``arc_length``
    (``[S]`` or ``[B, S]`` m).

    Returns:
        ``(positions [B, S, 3] m, unit tangents [B, S, 3])`` as float64 numpy arrays.
    """
    # copies: read-only views (np.broadcast_to) cannot back a torch tensor
    angle = torch.from_numpy(np.array(bending_angle, dtype=np.float64))
    phi = torch.from_numpy(np.array(direction, dtype=np.float64))
    kappa = angle / length
    curvature = torch.stack((-kappa * torch.sin(phi), kappa * torch.cos(phi)), -1)
    R, p = arc_poses(curvature, torch.from_numpy(np.array(arc_length, dtype=np.float64)))
    return p.numpy(), R[..., :, 2].numpy()


def tendon_length_gradients(
    tendons: list[Tendon], length: float, bounds: list[float] | None = None
) -> torch.Tensor:
    """``[T, 3 M]``: d(tendon length)/d(eps_j, kx_j, ky_j) of straight tendons (exact), for
    the ``M`` segments between ``bounds`` (m; default ``[0, length]``: one segment)."""
    bounds = [0.0, length] if bounds is None else bounds
    rows = []
    for t in tendons:
        end = t.end_on(length)
        row = []
        for a, b in itertools.pairwise(bounds):
            h = b - a if b <= end else 0.0  # the tendon runs through this segment
            row += [h, t.offset * h * math.sin(t.angle), -t.offset * h * math.cos(t.angle)]
        rows.append(row)
    return torch.tensor(rows, dtype=_DTYPE)


def piecewise_arc_poses(
    curvature: torch.Tensor,
    axial_strain: torch.Tensor,
    bounds: list[float],
    arc_length: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Poses along consecutive arcs: segment ``j`` (``bounds[j]`` to ``bounds[j + 1]`` m)
    with curvature ``[B, M, 2]`` 1/m and axial strain ``[B, M]``, sampled at ``[S]`` m.

    Returns:
        ``(R [B, S, 3, 3], p [B, S, 3] m)``.
    """
    B, S = curvature.shape[0], arc_length.numel()
    R = torch.empty(B, S, 3, 3, dtype=_DTYPE)
    p = torch.empty(B, S, 3, dtype=_DTYPE)
    R0 = torch.eye(3, dtype=_DTYPE).expand(B, 3, 3)
    p0 = torch.zeros(B, 3, dtype=_DTYPE)
    last = len(bounds) - 2
    for j, (a, b) in enumerate(itertools.pairwise(bounds)):
        here = (arc_length >= a) & ((arc_length < b) if j < last else (arc_length <= b))
        local = torch.cat((arc_length[here] - a, torch.tensor([b - a], dtype=_DTYPE)))
        Rl, pl = arc_poses(curvature[:, j], local, axial_strain[:, j])
        R[:, here] = R0[:, None] @ Rl[:, :-1]
        p[:, here] = p0[:, None] + (R0[:, None] @ pl[:, :-1, :, None])[..., 0]
        p0 = p0 + (R0 @ pl[:, -1, :, None])[..., 0]
        R0 = R0 @ Rl[:, -1]
    return R, p


def solve_constant_curvature(
    displacements: torch.Tensor,
    tendons: list[Tendon],
    length: float,
    axial_stiffness: float,
    bending_stiffness: float,
    arc_length: torch.Tensor,
) -> ConstantCurvatureSolution:
    """Minimum-energy (piecewise) arcs for displacements ``[B, T]`` m (see the module
    docstring); ``arc_length [S]`` m are where the poses are sampled."""
    B, n_all = displacements.shape
    straight = [i for i, t in enumerate(tendons) if t.is_straight]
    T = len(straight)
    bounds = segment_bounds(tendons, length)
    A = tendon_length_gradients([tendons[i] for i in straight], length, bounds)  # [T, 3 M]
    stiffness = torch.tensor([axial_stiffness, bending_stiffness, bending_stiffness], dtype=_DTYPE)
    spans = torch.tensor(bounds, dtype=_DTYPE).diff()
    h_inv = (1.0 / (spans[:, None] * stiffness)).reshape(-1)  # [3 M]
    M = (A * h_inv) @ A.T  # [T, T]: tendon length change per unit tension is -M
    d = displacements[:, straight]
    best_x = None
    best_tau = None
    found = torch.zeros(B, dtype=torch.bool)
    for k in range(T + 1):
        for subset in itertools.combinations(range(T), k):
            tau = torch.zeros(B, T, dtype=_DTYPE)
            if subset:
                idx = list(subset)
                tau[:, idx] = (torch.linalg.pinv(M[idx][:, idx]) @ d[:, idx].T).T
            gap = tau @ M.T - d  # >= 0: path no longer than the free tendon
            ok = (tau >= -1e-9 * (1.0 + tau.abs().amax(-1, keepdim=True))).all(-1)
            ok &= (gap >= -1e-12 * length).all(-1)
            if subset:  # an active set whose equations cannot all hold is no solution
                ok &= gap[:, list(subset)].abs().amax(-1) <= 1e-12 * length
            new = ok & ~found
            if bool(new.any()):
                x = -(tau @ A) * h_inv  # [B, 3]
                best_x = x if best_x is None else torch.where(new[:, None], x, best_x)
                best_tau = tau if best_tau is None else torch.where(new[:, None], tau, best_tau)
                found |= new
            if bool(found.all()):
                break
        if bool(found.all()):
            break
    if not bool(found.all()):  # cannot happen for a convex QP; guard against round-off
        bad = int((~found).nonzero()[0])
        raise RuntimeError(f"constant-curvature model found no active set for configuration {bad}")
    eps, kx, ky = best_x.reshape(B, -1, 3).unbind(-1)  # [B, M] each
    curvature = torch.stack((kx, ky), -1)
    tensions = torch.zeros(B, n_all, dtype=_DTYPE)
    tensions[:, straight] = best_tau.clamp_min(0.0)
    if len(bounds) == 2:
        R, p = arc_poses(curvature[:, 0], arc_length, eps[:, 0])
    else:
        R, p = piecewise_arc_poses(curvature, eps, bounds, arc_length)
    return ConstantCurvatureSolution(
        positions=p,
        rotations=R,
        curvature=curvature[:, 0],
        axial_strain=eps[:, 0],
        tensions=tensions,
        segment_curvature=curvature,
        segment_axial_strain=eps,
        segment_bounds=torch.tensor(bounds, dtype=_DTYPE),
    )
