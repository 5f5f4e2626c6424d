"""Batched SE(3) helpers for the rod's kinematics (torch, float64).

Twists are 6-vectors ``(v, u)``: linear part first, angular part second, both in
the body frame. A pose advances along the rod as ``g' = g [xi]^`` (body twist), so
for a constant twist over a step ``h`` the exact update is ``g(s + h) = g(s) exp(h xi)``.
"""

from __future__ import annotations

import math

import torch

# Below this rotation angle (rad) (t - sin t)/t^3 is replaced by its Taylor series.
_SMALL_ANGLE = 1e-3


def hat(w: torch.Tensor) -> torch.Tensor:
    """Skew matrix ``[w]x`` with ``[w]x a = w x a``: ``[..., 3] -> [..., 3, 3]``."""
    wx, wy, wz = w.unbind(-1)
    zero = torch.zeros_like(wx)
    return torch.stack((zero, -wz, wy, wz, zero, -wx, -wy, wx, zero), -1).reshape((*w.shape, 3))


def twist_bracket(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Lie bracket of body twists ``[a, b]`` in se(3): ``[..., 6] x [..., 6] -> [..., 6]``."""
    va, ua = a[..., :3], a[..., 3:]
    vb, ub = b[..., :3], b[..., 3:]
    return torch.cat(
        (torch.linalg.cross(ua, vb) - torch.linalg.cross(ub, va), torch.linalg.cross(ua, ub)), -1
    )


def se3_exp(xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Exponential of a twist ``(rho, omega)``: ``[..., 6] -> (R [..., 3, 3], p [..., 3])``.

    ``R = I + a W + b W^2 = (1 - b t^2) I + a W + b omega omega^T`` and
    ``p = (I + b W + c W^2) rho`` with ``W = [omega]x``, ``t = |omega|``,
    ``a = sin t / t``, ``b = (1 - cos t) / t^2 = (sin(t/2) / (t/2))^2 / 2``,
    ``c = (t - sin t) / t^3`` (Taylor series below ``_SMALL_ANGLE``).
    """
    rho, omega = xi[..., :3], xi[..., 3:]
    t2 = (omega * omega).sum(-1)
    t = t2.sqrt()
    a = torch.sinc(t / math.pi)
    half = torch.sinc(t / (2.0 * math.pi))
    b = 0.5 * half * half
    small = t < _SMALL_ANGLE
    t_safe = torch.where(small, torch.ones_like(t), t)
    c = torch.where(
        small, 1.0 / 6.0 - t2 / 120.0, (t_safe - torch.sin(t_safe)) / (t_safe * t_safe * t_safe)
    )
    b_omega = b[..., None] * omega
    R = hat(a[..., None] * omega) + b_omega[..., :, None] * omega[..., None, :]
    R = R + ((1.0 - b * t2)[..., None, None] * torch.eye(3, dtype=xi.dtype, device=xi.device))
    w_rho = torch.linalg.cross(omega, rho)
    p = rho + b[..., None] * w_rho + c[..., None] * torch.linalg.cross(omega, w_rho)
    return R, p


def magnus_step(xi_1: torch.Tensor, xi_2: torch.Tensor, h: torch.Tensor | float) -> torch.Tensor:
    """Fourth-order Magnus twist of one step from the twists at its two Gauss points.

    For ``g' = g [xi(s)]^`` on a step of length ``h`` with ``xi_1, xi_2`` sampled at
    ``h (1/2 -+ sqrt(3)/6)``, ``g(h) = g(0) exp(Omega)`` up to O(h^5) with
    ``Omega = h/2 (xi_1 + xi_2) + sqrt(3)/12 h^2 [xi_1, xi_2]``. Shapes ``[..., 6]``.
    """
    h = torch.as_tensor(h, dtype=xi_1.dtype)
    if h.dim() > 0:
        h = h[..., None]
    return 0.5 * h * (xi_1 + xi_2) + (3.0**0.5 / 12.0) * h * h * twist_bracket(xi_1, xi_2)


def magnus_partial(
    xi_1: torch.Tensor, xi_2: torch.Tensor, h: torch.Tensor, t: torch.Tensor
) -> torch.Tensor:
    """Magnus twist from the start of a step to ``t`` in ``[0, h]`` (third order in ``t``).

    The twist is taken linear in arc length through its values at the step's two
    Gauss points (``xi = a + b s``); then ``Omega(t) = a t + b t^2/2 + t^3/12 [a, b]``,
    which equals :func:`magnus_step` at ``t = h``. ``xi_1, xi_2 [..., 6]``; ``h`` and ``t``
    broadcast against ``[...]``.
    """
    g = 3.0**0.5 / 6.0
    h = h[..., None]
    t = t[..., None]
    b = (xi_2 - xi_1) / (2.0 * g * h)
    a = xi_1 - b * (h * (0.5 - g))
    return a * t + b * (t * t / 2.0) + (t**3 / 12.0) * twist_bracket(a, b)
