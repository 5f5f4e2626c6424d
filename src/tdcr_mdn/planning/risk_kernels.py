"""Compiled candidate search of ``colliding_samples``' exact mode (numba).

At one checked state, every (sample, vertex) and (sample, edge) pair whose sample's offset
is larger than the item's threshold (``|J delta| <= sigma |delta|``: below it no contact is
possible) is moved exactly (``J delta``) and kept only where its own move still allows
contact. numpy formed these pairs as arrays of several million rows per state; here they
are visited in place and only the kept ones (the surface queries) are written (a pass
that finds more than there is room for counts them and is run again with room).
``tests/planning/test_risk.py`` checks the result against every linearised body collided
one by one.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

_jit = numba.njit(cache=True, fastmath=False, error_model="numpy")
_ROOM = 1 << 16  # queries written in one pass; more are counted and the pass is rerun


@_jit
def _first_above(sorted_size, value):
    """The first index of ascending ``sorted_size`` whose entry exceeds ``value``."""
    lo, hi = 0, len(sorted_size)
    while lo < hi:
        mid = (lo + hi) // 2
        if sorted_size[mid] > value:
            hi = mid
        else:
            lo = mid + 1
    return lo


@_jit
def _move(jac, v, delta, s, out):
    """``out = J[v] delta[s]``; returns ``|out|``."""
    T = delta.shape[1]
    total = 0.0
    for k in range(3):
        acc = 0.0
        for t in range(T):
            acc += jac[v, k, t] * delta[s, t]
        out[k] = acc
        total += acc * acc
    return math.sqrt(total)


@_jit
def _vertex_pass(sorted_size, order, limit, first_item, jac, signed, position, delta,
                 clearance, slack, out_s, out_p):  # fmt: skip
    m = np.empty(3)
    k = 0
    for i in range(len(limit)):
        v = first_item + i
        for r in range(_first_above(sorted_size, limit[i]), len(sorted_size)):
            s = order[r]
            size = _move(jac, v, delta, s, m)
            if signed[v] - size - slack < clearance:
                if k < len(out_s):  # else only counted: the caller retries with room
                    out_s[k] = s
                    for j in range(3):
                        out_p[k, j] = position[v, j] + m[j]
                k += 1
    return k


@_jit
def _edge_pass(sorted_size, order, limit, a, b, jac, signed, position, delta, skip, slack,
               out_s, out_a, out_b):  # fmt: skip
    ma = np.empty(3)
    mb = np.empty(3)
    k = 0
    for e in range(len(limit)):
        va, vb = a[e], b[e]
        for r in range(_first_above(sorted_size, limit[e]), len(sorted_size)):
            s = order[r]
            if skip[s]:
                continue
            lowest = min(
                signed[va] - _move(jac, va, delta, s, ma), signed[vb] - _move(jac, vb, delta, s, mb)
            )
            length = 0.0
            for j in range(3):
                g = (position[vb, j] + mb[j]) - (position[va, j] + ma[j])
                length += g * g
            if lowest - slack < 0.5 * math.sqrt(length):
                if k < len(out_s):  # else only counted: the caller retries with room
                    out_s[k] = s
                    for j in range(3):
                        out_a[k, j] = position[va, j] + ma[j]
                        out_b[k, j] = position[vb, j] + mb[j]
                k += 1
    return k


@_jit
def _largest_singular(jac, out):
    P, _, T = jac.shape
    for p in range(P):
        # A = J J^T (3 x 3, symmetric), its largest eigenvalue in closed form
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for t in range(T):
            x, y, z = jac[p, 0, t], jac[p, 1, t], jac[p, 2, t]
            a00 += x * x
            a01 += x * y
            a02 += x * z
            a11 += y * y
            a12 += y * z
            a22 += z * z
        off = a01 * a01 + a02 * a02 + a12 * a12
        q = (a00 + a11 + a22) / 3.0
        d0, d1, d2 = a00 - q, a11 - q, a22 - q
        p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off
        if p2 <= 0.0:
            top = max(a00, a11, a22)
        else:
            r = math.sqrt(p2 / 6.0)
            b00, b11, b22 = d0 / r, d1 / r, d2 / r
            b01, b02, b12 = a01 / r, a02 / r, a12 / r
            det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
                   + b02 * (b01 * b12 - b11 * b02))  # fmt: skip
            half = min(max(0.5 * det, -1.0), 1.0)
            top = q + 2.0 * r * math.cos(math.acos(half) / 3.0)
        # rounding margin: a bound must not fall below the true value
        out[p] = math.sqrt(max(top, 0.0)) * (1.0 + 1e-7) + 1e-300


def largest_singular_values(jacobian: np.ndarray) -> np.ndarray:
    """``[P]``: each ``jacobian [P, 3, T]``'s largest singular value, from above (a relative
    margin of 1e-7 over the closed form's rounding; never 0), so ``|J delta| <= value |delta|``."""
    jac = np.ascontiguousarray(jacobian, dtype=np.float64)
    if jac.ndim != 3 or jac.shape[1] != 3:
        raise ValueError(f"jacobian: expected [P, 3, T], got {jac.shape}")
    out = np.empty(len(jac))
    _largest_singular(jac, out)
    return out


def _collect(run: Any, n_points: int) -> tuple[np.ndarray, ...]:
    """``run(samples [room], points [room, 3] x n_points)`` fills its buffers and returns
    how many rows it found; rerun with room for all of them when they did not fit."""
    room = _ROOM
    while True:
        out = (np.empty(room, np.int64), *(np.empty((room, 3)) for _ in range(n_points)))
        n = run(*out)
        if n <= room:
            return tuple(x[:n] for x in out)
        room = n


def vertex_queries(
    sorted_size: np.ndarray,
    order: np.ndarray,
    limit: np.ndarray,
    first_item: int,
    jacobian: np.ndarray,
    signed: np.ndarray,
    position: np.ndarray,
    delta: np.ndarray,
    clearance: float,
    slack: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The (sample, moved vertex) pairs to ask the surface about at one state.

    Vertices ``first_item + i`` (``i < len(limit)``, rows of ``jacobian [P, 3, T]``,
    ``signed [P]``, ``position [P, 3]``) against samples ``order[r]`` (rows of
    ``delta [s, T]``, ``sorted_size = |delta[order]|`` ascending): a pair is formed where
    the sample's size exceeds ``limit[i]`` and kept where ``signed - |J delta| - slack <
    clearance``. Returns the samples ``[N]`` and the moved vertices ``[N, 3]`` m.
    """
    args = (sorted_size, order, limit, int(first_item), jacobian, signed, position, delta,
            float(clearance), float(slack))  # fmt: skip
    return _collect(lambda *out: _vertex_pass(*args, *out), n_points=1)


def edge_queries(
    sorted_size: np.ndarray,
    order: np.ndarray,
    limit: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    jacobian: np.ndarray,
    signed: np.ndarray,
    position: np.ndarray,
    delta: np.ndarray,
    skip: np.ndarray,
    slack: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (sample, moved edge) pairs to ask the surface about at one state.

    Edges ``(a[e], b[e])`` (vertex rows as in :func:`vertex_queries`) against the samples
    beyond ``limit[e]`` that ``skip`` (``[s]`` bool) does not exclude; kept where one moved
    end lies within half the moved edge's length (plus ``slack``) of the surface by the
    bound ``signed - |J delta|``. Returns the samples ``[N]`` and the moved ends
    ``[N, 3]``, ``[N, 3]`` m.
    """
    args = (sorted_size, order, limit, a, b, jacobian, signed, position, delta, skip,
            float(slack))  # fmt: skip
    return _collect(lambda *out: _edge_pass(*args, *out), n_points=2)


def warm_up() -> None:
    """Compile the kernels into numba's on-disk cache (``make`` runs this on install)."""
    size, order, one = np.zeros(1), np.zeros(1, np.int64), np.zeros(1)
    jac, signed, pos, delta = np.zeros((1, 3, 2)), np.ones(1), np.zeros((1, 3)), np.zeros((1, 2))
    vertex_queries(size, order, one, 0, jac, signed, pos, delta, 0.0, 1e-6)
    largest_singular_values(jac)
    idx = np.zeros(1, np.int64)
    edge_queries(size, order, one, idx, idx, jac, signed, pos, delta, np.zeros(1, bool), 1e-6)
