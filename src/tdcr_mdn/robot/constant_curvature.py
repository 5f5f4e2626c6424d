"""Classical constant-curvature model with tendon-displacement input (the baseline).

Assumptions: the backbone is one circular arc with curvature ``u = (kx, ky, 0)`` per unit
reference length and axial strain ``eps`` (no shear, no torsion, no gravity, no external
load); its energy is ``L/2 (EA eps^2 + EI |u|^2)``. A straight tendon at angle ``phi`` has the
exact arc length ``L (1 + eps + delta (kx sin phi - ky cos phi))``. A helical tendon's
length is taken to first order in ``(eps, kx, ky)`` about the straight rod, its lever arm
averaged along the helix; the torsion it causes is ignored. Each tendon is an
inextensible string of length ``rest_length - d``: a slack tendon (path shorter than that)
carries no tension. The arc is the minimum-energy one satisfying all tendon constraints
(a strictly convex quadratic programme in three unknowns whose multipliers are the
tensions), solved exactly by enumerating the active sets. With only straight tendons and
no load this coincides with the Cosserat solution (the tendon tangents stay on the body z
axis, so shear and torsion vanish); with an inextensible backbone (``EA -> inf``) it is the
textbook constant-curvature kinematics.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import torch

from tdcr_mdn.robot.lie import se3_exp
from tdcr_mdn.robot.routing import Tendon

_DTYPE = torch.float64


@dataclass
class ConstantCurvatureSolution:
    """Arc of each configuration.

    Attributes:
        positions: ``[B, S, 3]`` m at the robot's node arc lengths, base frame.
        rotations: ``[B, S, 3, 3]``.
        curvature: ``[B, 2]`` 1/m, ``(kx, ky)`` per unit reference length.
        axial_strain: ``[B]``.
        tensions: ``[B, T]`` N (Lagrange multipliers of the tendon constraints).
    """

    positions: torch.Tensor
    rotations: torch.Tensor
    curvature: torch.Tensor
    axial_strain: torch.Tensor
    tensions: torch.Tensor


def tendon_length_gradients(tendons: list[Tendon], length: float) -> torch.Tensor:
    """``[T, 3]``: d(tendon length)/d(eps, kx, ky) at the straight rod (exact if straight)."""
    rows = []
    for t in tendons:
        norm = math.hypot(1.0, t.offset * t.twist)
        if t.twist == 0.0:
            int_sin, int_cos = length * math.sin(t.angle), length * math.cos(t.angle)
        else:
            a, b = t.angle, t.angle + t.twist * length
            int_sin = (math.cos(a) - math.cos(b)) / t.twist
            int_cos = (math.sin(b) - math.sin(a)) / t.twist
        rows.append([length / norm, t.offset * int_sin / norm, -t.offset * int_cos / norm])
    return torch.tensor(rows, dtype=_DTYPE)


def solve_constant_curvature(
    displacements: torch.Tensor,
    tendons: list[Tendon],
    length: float,
    axial_stiffness: float,
    bending_stiffness: float,
    arc_length: torch.Tensor,
) -> ConstantCurvatureSolution:
    """Minimum-energy arcs for displacements ``[B, T]`` m (see the module docstring)."""
    B, T = displacements.shape
    A = tendon_length_gradients(tendons, length)  # [T, 3]
    h_inv = 1.0 / (length * torch.tensor([axial_stiffness, bending_stiffness, bending_stiffness]))
    h_inv = h_inv.to(_DTYPE)
    M = (A * h_inv) @ A.T  # [T, T]: tendon length change per unit tension is -M
    d = displacements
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
    eps, kx, ky = best_x.unbind(-1)
    zero = torch.zeros_like(eps)
    twist = torch.stack((zero, zero, 1.0 + eps, kx, ky, zero), -1)  # [B, 6]
    R, p = se3_exp(arc_length[None, :, None] * twist[:, None, :])
    return ConstantCurvatureSolution(
        positions=p,
        rotations=R,
        curvature=torch.stack((kx, ky), -1),
        axial_strain=eps,
        tensions=best_tau.clamp_min(0.0),
    )
