"""The compiled candidate search of the exact mode against its numpy definition."""

from __future__ import annotations

import numpy as np
import pytest

from tdcr_mdn.planning import risk_kernels
from tdcr_mdn.planning.risk_kernels import edge_queries, vertex_queries


def _problem(seed: int = 0):
    rng = np.random.default_rng(seed)
    P, S, T = 30, 50, 4
    jac = rng.normal(scale=0.5, size=(P, 3, T))
    signed = rng.uniform(0.0, 2e-3, P)
    position = rng.normal(size=(P, 3))
    delta = rng.normal(scale=1e-3, size=(S, T))
    size = np.linalg.norm(delta, axis=1)
    order = np.argsort(size, kind="stable")
    limit = rng.uniform(0.0, 3e-3, P)
    return jac, signed, position, delta, size, order, limit


@pytest.mark.parametrize("room", [None, 3])
def test_vertex_queries_are_the_pairs_beyond_the_limit_that_may_touch(monkeypatch, room) -> None:
    if room is not None:  # a pass that overflows its room is run again
        monkeypatch.setattr(risk_kernels, "_ROOM", room)
    jac, signed, position, delta, size, order, limit = _problem()
    first, clearance, slack = 5, 5e-4, 1e-6
    s, moved = vertex_queries(size[order], order, limit[first:], first, jac, signed, position,
                              delta, clearance, slack)  # fmt: skip
    expected = set()
    for v in range(first, len(limit)):
        for r in np.flatnonzero(size > limit[v]):
            m = jac[v] @ delta[r]
            if signed[v] - np.linalg.norm(m) - slack < clearance:
                expected.add((int(r), *np.round(position[v] + m, 12)))
    got = {(int(a), *np.round(p, 12)) for a, p in zip(s, moved, strict=True)}
    assert got == expected and len(s) == len(expected) > 3


@pytest.mark.parametrize("room", [None, 2])
def test_edge_queries_skip_and_keep_the_edges_that_may_touch(monkeypatch, room) -> None:
    if room is not None:
        monkeypatch.setattr(risk_kernels, "_ROOM", room)
    jac, signed, position, delta, size, order, limit = _problem(1)
    position *= 1e-3  # edges of about a millimetre
    a, b = np.arange(0, 20), np.arange(1, 21)
    skip = np.zeros(len(delta), bool)
    skip[::7] = True
    s, end_a, end_b = edge_queries(size[order], order, limit[:20], a, b, jac, signed, position,
                                   delta, skip, 1e-6)  # fmt: skip
    expected = set()
    for e in range(20):
        for r in np.flatnonzero((size > limit[e]) & ~skip):
            ma, mb = jac[a[e]] @ delta[r], jac[b[e]] @ delta[r]
            pa, pb = position[a[e]] + ma, position[b[e]] + mb
            low = min(signed[a[e]] - np.linalg.norm(ma), signed[b[e]] - np.linalg.norm(mb))
            if low - 1e-6 < 0.5 * np.linalg.norm(pb - pa):
                expected.add((int(r), *np.round(pa, 12), *np.round(pb, 12)))
    got = {
        (int(r), *np.round(p, 12), *np.round(q, 12))
        for r, p, q in zip(s, end_a, end_b, strict=True)
    }
    assert got == expected and len(s) == len(expected) > 2
    assert not skip[s].any()


def test_largest_singular_values_bound_the_jacobians_from_above() -> None:
    rng = np.random.default_rng(2)
    jac = rng.normal(size=(500, 3, 4)) * rng.uniform(1e-6, 1.0, size=(500, 1, 1))
    jac[0] = 0.0  # a vertex that does not move
    jac[1] = np.diag([2.0, 2.0, 2.0, 0.0])[:3]  # repeated eigenvalues
    jac[2, :, 1:] = 0.0  # rank one
    jac[3] = np.diag([1.0, 1.0, 0.5, 0.0])[:3]  # the two largest equal (the ill-posed case)
    jac[4] = jac[3] + 1e-9 * rng.normal(size=(3, 4))
    exact = np.linalg.svd(jac, compute_uv=False)[:, 0]
    got = risk_kernels.largest_singular_values(jac)
    assert (got >= exact).all() and got[0] > 0
    np.testing.assert_allclose(got, exact, rtol=3e-7, atol=1e-290)
    with pytest.raises(ValueError, match="jacobian"):
        risk_kernels.largest_singular_values(np.zeros((2, 2, 4)))
