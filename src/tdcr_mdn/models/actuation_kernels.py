"""Compiled loops of the actuation model's sampling (numba): one pass per sample and state.

``P_robot`` draws ``S`` realisations along ``W`` checked states (a thousand along a few
hundred). The same arithmetic as numpy's broadcasting (an inverse-CDF pick of the
component, ``mu_k + L_k z``; the play operator of the motion memory, state by state) would
gather ``[S, W, T, T]`` factor copies and run a Python loop over the states; here each
``(s, w)`` is a few scalar operations in the cache.
``tests/models/test_actuation_kernels.py`` checks both against the numpy formulas they
replace.
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, fastmath=False, error_model="numpy")


@_jit
def _pick(weights, means, tril, u, z, out):
    S, B = u.shape
    K, T = means.shape[1], means.shape[2]
    cdf = np.empty(K)
    for b in range(B):
        total = 0.0
        for k in range(K):
            total += weights[b, k]
            cdf[k] = total
        for s in range(S):
            k = 0
            for j in range(K):
                if u[s, b] > cdf[j]:
                    k += 1
            k = min(k, K - 1)
            for i in range(T):
                acc = 0.0
                for j in range(i + 1):  # lower triangular
                    acc += tril[b, k, i, j] * z[s, b, j]
                out[s, b, i] = means[b, k, i] + acc


def pick_offsets(
    weights: np.ndarray, means: np.ndarray, tril: np.ndarray, u: np.ndarray, z: np.ndarray
) -> np.ndarray:
    """``mu_k + L_k z`` with ``k`` the inverse-CDF pick of ``u`` under ``weights``.

    Args:
        weights: ``[B, K]`` mixture weights per configuration.
        means, tril: ``[B, K, T]`` means and ``[B, K, T, T]`` lower-triangular factors.
        u: uniforms broadcastable to ``[S, B]``.
        z: standard normals broadcastable to ``[S, B, T]``.

    Returns:
        ``[S, B, T]`` float64.
    """
    w = np.ascontiguousarray(weights, dtype=np.float64)
    means = np.ascontiguousarray(means, dtype=np.float64)
    tril = np.ascontiguousarray(tril, dtype=np.float64)
    if w.ndim != 2 or means.ndim != 3 or means.shape[:2] != w.shape:
        raise ValueError(f"weights {w.shape}, means {means.shape}: expected [B, K], [B, K, T]")
    T = means.shape[-1]
    if tril.shape != (*means.shape, T):
        raise ValueError(f"tril {tril.shape}: expected {(*means.shape, T)} (means {means.shape})")
    B = len(w)
    u = np.asarray(u, dtype=np.float64)
    S = u.shape[0] if u.ndim else 1
    u = np.broadcast_to(u, (S, B))  # ValueError naming the shapes when they do not fit
    z = np.broadcast_to(np.asarray(z, dtype=np.float64), (S, B, T))
    out = np.empty((S, B, T))
    _pick(w, means, tril, u, z, out)
    return out


@_jit
def _play(states, starts, width, out):
    n, T = starts.shape
    W = states.shape[0]
    for s in range(n):
        for t in range(T):
            d = states[0, t]
            m = (d - starts[s, t]) / width
            m = min(max(m, -1.0), 1.0)
            out[s, 0, t] = m
            for w in range(1, W):
                y = states[w - 1, t] - width * m
                d = states[w, t]
                y = min(max(y, d - width), d + width)
                m = (d - y) / width
                out[s, w, t] = m


def play_memory(states: np.ndarray, starts: np.ndarray, width: float) -> np.ndarray:
    """``[n, W, T]`` motion memory along ``states [W, T]`` m after straight approaches from
    ``starts [n, T]`` m: ``motion_memory`` at the first state, then ``advance_memory`` from
    each state to the next (a play operator of half-width ``width`` m)."""
    states = np.ascontiguousarray(states, dtype=np.float64)
    starts = np.ascontiguousarray(starts, dtype=np.float64)
    if states.ndim != 2 or starts.ndim != 2 or starts.shape[1] != states.shape[1]:
        raise ValueError(f"states {states.shape}, starts {starts.shape}: expected [W, T], [n, T]")
    if not width > 0:
        raise ValueError(f"width={width!r}: must be > 0 (metres)")
    out = np.empty((len(starts), *states.shape))
    _play(states, starts, float(width), out)
    return out


def warm_up() -> None:
    """Compile the kernels into numba's on-disk cache (``make`` runs this on install)."""
    pick_offsets(np.ones((1, 1)), np.zeros((1, 1, 2)), np.eye(2)[None, None], np.zeros(1),
                 np.zeros((1, 1, 2)))  # fmt: skip
    play_memory(np.zeros((2, 2)), np.zeros((1, 2)), 1.0)
