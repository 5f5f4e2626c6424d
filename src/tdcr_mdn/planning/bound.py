"""The point bound: an upper bound on the probability that a point drawn from a Gaussian
mixture lies outside free space, and Monte Carlo estimates of that probability.

Patil et al. (2012) bound the probability that a point drawn from one Gaussian lies
beyond polygonal obstacles with a convex free region; this module extends it to
mixtures by weighting each component's bound (:func:`point_bound`). It is a statement
about **one point** of the predicted distribution, not about the robot: the probability
that the robot's body collides is a different, larger quantity (``P_robot``), which a
per-point mixture cannot give. For component ``i`` (weight ``w_i``, mean ``mu_i``, precision
factor ``U_i``) map the mesh by ``y = U_i (x - mu_i)``: the component becomes a standard
normal and triangles stay triangles. Then, greedily,

1. take the closest point ``q`` of the remaining triangles to the origin (exact, see
   :mod:`tdcr_mdn.planning.geometry`), ``b = |q|``, ``a = q / b``;
2. add the half-space ``{y : a . y < b}`` (it contains the origin);
3. drop every remaining triangle that lies entirely outside it (``a . v >= b`` for its
   three vertices: the closest triangle always does), repeat until none remain.

The intersection ``P`` of the half-spaces is convex, contains the origin and meets no
triangle in its interior. If the segment from ``mu_i`` to a point crosses the mesh, the
point is outside ``P`` (a point inside would see the whole segment inside ``P``), so

    P(not free | i) <= sum_j P(a_j . y >= b_j) = sum_j (1 - Phi(b_j)),

and the mixture bound is ``clip(sum_i w_i sum_j (1 - Phi(b_ij)), 0, 1)``. A component
whose mean lies on the surface, or outside a closed cavity, contributes ``w_i * 1``.
Triangles in the plane of a half-space (within 1e-12 relative, e.g. the rest of a flat
wall) are dropped with it, and the offset ``b`` is lowered to their lowest vertex, so
every dropped triangle is outside its half-space exactly and the bound stays an upper
bound despite rounding.

Prefilter (never changes the result beyond ``tolerance``): the closest points are
taken in increasing order of distance, so every triangle at whitened distance above
``c`` can only create half-spaces with ``b > c``, and at most one per triangle. With
``c = -Phi^-1(tolerance / F)`` for ``F`` triangles their total is below ``tolerance``
(default 1e-16, below the resolution of a float64 probability near 1), so they are
skipped. Skipping them is safe to decide before whitening a triangle: every point
within ``rho`` of a centre ``g`` is at whitened distance at least
``|U (g - mu)| - |U|_2 rho``. The triangles are grouped into spatial clusters with bounding
spheres (:mod:`tdcr_mdn.planning.triangle_index`): a cluster whose lower bound exceeds
``c`` is skipped whole, and of the rest only the triangles whose own bounding-sphere
bound is <= c are whitened and get exact closest points.

Along a trajectory of waypoint bounds ``p_t``:

- :func:`trajectory_point_bound`, the paper's ``1 - prod_t (1 - p_t)``: the probability
  that at least one waypoint's point is outside if the waypoints' points were
  independent (they are not: the shapes of neighbouring waypoints are strongly
  dependent); it grows with the number of waypoints.
- :func:`trajectory_point_bound_sum`, the union bound ``min(1, sum_t p_t)``: a true upper
  bound on the probability that the point drawn at some waypoint is outside, whatever
  the dependence between waypoints (it is never below the paper's form).

The probability the point bound bounds is estimated by plain Monte Carlo
(:func:`monte_carlo_point_hits`, hit counts for exact binomial tests) and, where it is
small, by importance sampling (:func:`importance_point_probability`): each component
is sampled from a defensive mixture of itself and a copy widened ``scale`` times, and
every sample is weighted by the density ratio, so samples reach the tail and the
weights stay below ``1 / defensive``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from tdcr_mdn.planning.environment import Environment
from tdcr_mdn.planning.geometry import closest_to_origin_soa
from tdcr_mdn.planning.triangle_index import TriangleIndex, near_triangles, triangle_index

DEFAULT_TOLERANCE = 1e-16
# Whitened distance below which a mean counts as lying on the surface.
_ON_SURFACE = 1e-12
# Relative tolerance for "a triangle lies in the plane of a half-space".
_PLANE_TOLERANCE = 1e-12


def _to_numpy(name: str, value: Any) -> tuple[np.ndarray, float]:
    """float64 copy of a torch or numpy array and the tolerance of its source dtype on a
    sum of weights (float64 1e-6, float32 1e-4, half 1e-2: ``normalisation_tolerance``)."""
    if hasattr(value, "detach"):
        value = value.detach().cpu()
        size = value.element_size() if value.is_floating_point() else 8
        value = value.double().numpy()
    else:
        dtype = getattr(value, "dtype", np.dtype(np.float64))
        size = dtype.itemsize if np.issubdtype(dtype, np.floating) else 8
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"gmm.{name}: expected an array of numbers ({err})") from None
    if not np.isfinite(arr).all():
        bad = [int(i) for i in np.argwhere(~np.isfinite(arr))[0]]
        raise ValueError(f"gmm.{name}: contains NaN or inf ({name}{bad}={arr[tuple(bad)]})")
    return arr, 1e-6 if size >= 8 else 1e-4 if size >= 4 else 1e-2


def check_environment(env: Any, name: str = "env") -> Environment:
    """``env`` if it is an :class:`Environment`, else TypeError naming ``name``."""
    if not isinstance(env, Environment):
        raise TypeError(
            f"{name}: expected a tdcr_mdn.planning.Environment (load_environment, "
            f"make_cavity), got {type(env).__name__}"
        )
    return env


def mixture_arrays(gmm: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64 ``(weights [B, K], means [B, K, 3] m, precision_factors [B, K, 3, 3] 1/m)``.

    Accepts a :class:`tdcr_mdn.models.GaussianMixture` (or anything with those three
    attributes, torch or numpy) and checks what the bound relies on, raising ValueError
    naming the field, the offending value and what is allowed: consistent shapes with
    ``K >= 1``, finite values, weights non-negative with every row summing to 1 (within
    1e-6 for float64 sources, 1e-4 for float32), ``U`` upper triangular (exact zeros below
    the diagonal) with a positive diagonal.
    """
    try:
        w, mu, u = gmm.weights, gmm.means, gmm.precision_factors
    except AttributeError as err:
        raise TypeError(
            f"gmm: expected a GaussianMixture (weights, means, precision_factors), "
            f"got {type(gmm).__name__}"
        ) from err
    (w, tol), (mu, _), (u, _) = (
        _to_numpy(n, v) for n, v in (("weights", w), ("means", mu), ("precision_factors", u))
    )
    if w.ndim != 2 or mu.shape != (*w.shape, 3) or u.shape != (*w.shape, 3, 3) or w.shape[1] < 1:
        raise ValueError(
            f"gmm: expected weights [B, K >= 1], means [B, K, 3], precision_factors "
            f"[B, K, 3, 3]; got {w.shape}, {mu.shape}, {u.shape}"
        )
    if w.size and w.min() < 0:
        bad = [int(i) for i in np.unravel_index(w.argmin(), w.shape)]
        raise ValueError(
            f"gmm.weights: must be non-negative, weights{bad}={w[tuple(bad)]:.6g}; "
            "allowed are non-negative rows summing to 1"
        )
    sums = w.sum(axis=1)
    if len(sums) and np.abs(sums - 1).max() > tol:
        i = int(np.abs(sums - 1).argmax())
        raise ValueError(
            f"gmm.weights: every row must sum to 1 (within {tol:g}), row {i} sums to "
            f"{sums[i]:.9g}; the bound would be scaled by that sum"
        )
    lower = np.abs(np.tril(u, k=-1))
    if lower.size and lower.max() > 0:
        bad = [int(i) for i in np.unravel_index(lower.argmax(), lower.shape)]
        raise ValueError(
            f"gmm.precision_factors: must be upper triangular (U, precision U^T U), entry "
            f"{bad}={u[tuple(bad)]:.6g} is below the diagonal; a lower factor L (precision "
            "L L^T) is U = L^T"
        )
    diag = np.diagonal(u, axis1=-2, axis2=-1)
    if diag.size and diag.min() <= 0:
        bad = [int(i) for i in np.unravel_index(diag.argmin(), diag.shape)]
        raise ValueError(
            f"gmm.precision_factors: diagonal must be positive, U{[*bad[:2], bad[2], bad[2]]}"
            f"={diag[tuple(bad)]:.6g}"
        )
    return w, mu, u


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name}={value!r}: expected an integer >= 1")
    return int(value)


def prefilter_cutoff(n_triangles: int, tolerance: float = DEFAULT_TOLERANCE) -> float:
    """Whitened distance beyond which triangles are skipped: ``-Phi^-1(tolerance / F)``."""
    if not 0 < tolerance < 1:
        raise ValueError(f"tolerance={tolerance}: must be in (0, 1)")
    return float(-ndtri(tolerance / max(n_triangles, 1)))


def component_bounds(
    gmm: Any,
    env: Environment,
    *,
    prefilter: bool = True,
    tolerance: float = DEFAULT_TOLERANCE,
    chunk_size: int = 32,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-component terms ``sum_j (1 - Phi(b_ij))`` and half-space counts.

    Returns:
        terms ``[B, K]`` (``inf`` where the mean is on the surface or outside a closed
        cavity, i.e. where only the trivial bound 1 holds) and ``n_halfspaces [B, K]``.
    """
    _, mu, u = mixture_arrays(gmm)
    return _component_bounds(mu, u, env, prefilter, tolerance, chunk_size)


def _component_bounds(
    mu: np.ndarray,
    u: np.ndarray,
    env: Environment,
    prefilter: bool,
    tolerance: float,
    chunk_size: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`component_bounds` of checked arrays (:func:`mixture_arrays`)."""
    check_environment(env)
    step = _positive_int("chunk_size", chunk_size)
    b, k = mu.shape[:2]
    terms = np.empty((b, k))
    counts = np.empty((b, k), dtype=np.int64)
    index = triangle_index(env)
    cutoff = prefilter_cutoff(env.n_triangles, tolerance) if prefilter else np.inf
    for start in range(0, b, step):
        sl = slice(start, start + step)
        t, c = _rows_bound(mu[sl].reshape(-1, 3), u[sl].reshape(-1, 3, 3), env, index, cutoff)
        terms[sl] = t.reshape(-1, k)
        counts[sl] = c.reshape(-1, k)
    return terms, counts


def point_bound(
    gmm: Any,
    env: Environment,
    *,
    prefilter: bool = True,
    tolerance: float = DEFAULT_TOLERANCE,
    chunk_size: int = 32,
) -> np.ndarray:
    """The point bound: an upper bound on the probability that a point drawn from the
    mixture lies outside free space (Patil et al. 2012, extended to mixtures).

    A point drawn from component ``i`` is outside free space when the segment from
    ``mu_i`` to it crosses the mesh (and, under a closed rule, ``"cavity"`` or
    ``"outside"``, when it is not on the free side: :meth:`Environment.inside`).
    This is not the probability that the robot collides.

    Args:
        gmm: mixture of batch ``B`` (weights ``[B, K]``, means ``[B, K, 3]`` m,
            precision factors ``[B, K, 3, 3]``), in the environment's (robot-base) frame;
            checked by :func:`mixture_arrays` (ValueError naming the field).
        env: the environment.
        prefilter: skip triangles that cannot matter (see the module docstring);
            ``False`` processes every triangle (reference for tests).
        tolerance: the most the prefilter may change the bound by.
        chunk_size: configurations processed together (memory versus speed).

    Returns:
        ``[B]`` float64 bounds in [0, 1].
    """
    w, mu, u = mixture_arrays(gmm)
    terms, _ = _component_bounds(mu, u, env, prefilter, tolerance, chunk_size)
    terms = np.where(np.isinf(terms), 1.0, terms)  # only the trivial bound: w_i * 1
    return np.clip((w * terms).sum(axis=1), 0.0, 1.0)


def _waypoint_bounds(waypoint_bounds: Any) -> np.ndarray:
    p = np.asarray(waypoint_bounds, dtype=np.float64)
    if p.ndim == 0 or not np.isfinite(p).all() or (p < 0).any() or (p > 1).any():
        raise ValueError("waypoint_bounds: expected finite probabilities in [0, 1], shape [..., T]")
    return p


def trajectory_point_bound(waypoint_bounds: Any) -> np.ndarray:
    """The paper's trajectory form ``1 - prod_t (1 - p_t)`` over the last axis.

    Exact for independent waypoints (an assumption, not a property of a robot's motion);
    grows with the number of waypoints. ``[..., T]`` -> ``[...]``.
    """
    p = _waypoint_bounds(waypoint_bounds)
    with np.errstate(divide="ignore"):  # log1p(-1) = -inf gives exactly 1
        return -np.expm1(np.log1p(-p).sum(axis=-1))


def trajectory_point_bound_sum(waypoint_bounds: Any) -> np.ndarray:
    """The union bound ``min(1, sum_t p_t)`` over the last axis. ``[..., T]`` -> ``[...]``.

    An upper bound on the probability that the point drawn at some waypoint lies outside
    free space, whatever the dependence between the waypoints.
    """
    return np.minimum(_waypoint_bounds(waypoint_bounds).sum(axis=-1), 1.0)


def _rows_bound(
    mu: np.ndarray, u: np.ndarray, env: Environment, index: TriangleIndex, cutoff: float
) -> tuple[np.ndarray, np.ndarray]:
    """Bound terms for R components (``mu [R, 3]``, ``u [R, 3, 3]``) -> ``[R]``, ``[R]``."""
    r = len(mu)
    n_tri = index.coords.shape[1]
    trivial = np.zeros(r, dtype=bool)
    if env.is_closed:
        trivial |= ~env.inside(mu)

    # --- prefilter: the triangles that can reach whitened distance <= cutoff
    if np.isfinite(cutoff):
        row_id, tri_id = near_triangles(mu, u, index, cutoff)
    else:
        row_id = np.repeat(np.arange(r), n_tri)
        tri_id = np.tile(np.arange(n_tri), r)

    # --- whitened triangles y = U (x - mu) (U upper triangular) and exact closest points.
    coords = index.coords[:, tri_id]
    m0, m1, m2 = mu[row_id].T
    u00, u01, u02 = u[row_id, 0].T
    u11, u12, u22 = u[row_id, 1, 1], u[row_id, 1, 2], u[row_id, 2, 2]
    for v in range(3):
        x0, x1, x2 = coords[3 * v] - m0, coords[3 * v + 1] - m1, coords[3 * v + 2] - m2
        coords[3 * v] = u00 * x0 + u01 * x1 + u02 * x2
        coords[3 * v + 1] = u11 * x1 + u12 * x2
        coords[3 * v + 2] = u22 * x2
    q, _ = closest_to_origin_soa(coords)
    dist = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    touching = np.zeros(r, dtype=bool)
    touching[row_id[dist <= _ON_SURFACE]] = True
    trivial |= touching
    keep = (dist <= cutoff) & ~trivial[row_id]

    terms = np.zeros(r)
    counts = np.zeros(r, dtype=np.int64)
    if keep.any():
        terms_g, counts_g = _greedy_halfspaces(
            row_id[keep], coords[:, keep], q[:, keep], dist[keep], r
        )
        terms += terms_g
        counts += counts_g
    terms[trivial] = np.inf
    return terms, counts


def solve_triangular_batch(u: np.ndarray) -> np.ndarray:
    """Inverses of upper-triangular ``[R, 3, 3]`` matrices (``U^-1``, so ``Sigma = U^-1 U^-T``).

    Closed form: back substitution written out for 3 x 3.
    """
    a, b, c = u[:, 0, 0], u[:, 0, 1], u[:, 0, 2]
    d, e, f = u[:, 1, 1], u[:, 1, 2], u[:, 2, 2]
    inv = np.zeros_like(u)
    inv[:, 0, 0] = 1.0 / a
    inv[:, 1, 1] = 1.0 / d
    inv[:, 2, 2] = 1.0 / f
    inv[:, 0, 1] = -b / (a * d)
    inv[:, 1, 2] = -e / (d * f)
    inv[:, 0, 2] = (b * e - c * d) / (a * d * f)
    return inv


def _greedy_halfspaces(
    row_id: np.ndarray, coords: np.ndarray, q: np.ndarray, dist: np.ndarray, n_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Run the half-space construction for all rows at once on flat (ragged) arrays.

    Args: ``row_id [M]``, whitened triangles ``coords [9, M]``, their closest points
    ``q [3, M]`` and distances ``dist [M]``; ``n_rows`` rows (components).

    Entries are sorted by (row, distance), so a row's first live entry is its closest
    remaining triangle; each round keeps only the entries still live.
    """
    order = np.lexsort((dist, row_id))
    rows = row_id[order]
    coords = coords[:, order]
    dist_sorted = dist[order]
    tol = _PLANE_TOLERANCE * np.maximum(np.abs(coords).max(axis=0) * np.sqrt(3.0), dist_sorted)
    entry = order  # index into q and dist of each live entry (those are never compacted)
    terms = np.zeros(n_rows)
    counts = np.zeros(n_rows, dtype=np.int64)
    b_row = np.empty(n_rows)
    normal_row = np.empty((3, n_rows))
    while rows.size:
        is_first = np.empty(rows.size, dtype=bool)
        is_first[0] = True
        np.not_equal(rows[1:], rows[:-1], out=is_first[1:])
        picked = rows[is_first]
        first = entry[is_first]
        b_row[picked] = dist[first]
        normal_row[:, picked] = q[:, first] / dist[first]
        nx, ny, nz = normal_row[:, rows]
        threshold = b_row[rows] - tol
        # Removed = all three vertices beyond the plane; test vertex a on every entry and
        # the other two only where a is beyond (few entries: the test is mostly "no").
        proj = coords[0] * nx + coords[1] * ny + coords[2] * nz
        cand = np.flatnonzero((proj >= threshold) | is_first)
        cx, cy, cz = nx[cand], ny[cand], nz[cand]
        proj_c = np.minimum(
            proj[cand],
            np.minimum(
                coords[3, cand] * cx + coords[4, cand] * cy + coords[5, cand] * cz,
                coords[6, cand] * cx + coords[7, cand] * cy + coords[8, cand] * cz,
            ),
        )
        removed_c = proj_c >= threshold[cand]
        removed_c[is_first[cand]] = True  # the closest triangle lies beyond its own plane
        # Lower the offset to the lowest removed vertex so every removed triangle lies
        # outside the half-space exactly (only differs from b by rounding).
        b_eff = b_row.copy()
        np.minimum.at(b_eff, rows[cand[removed_c]], proj_c[removed_c])
        terms[picked] += ndtr(-b_eff[picked])
        counts[picked] += 1
        keep = np.ones(rows.size, dtype=bool)
        keep[cand[removed_c]] = False
        rows, entry, tol, coords = rows[keep], entry[keep], tol[keep], coords[:, keep]
    return terms, counts


# ---------------------------------------------------------------------- Monte Carlo
# Points sampled and ray-cast together (memory versus call overhead).
_POINTS_PER_CALL = 400_000


def _outside_free_space(env: Environment, starts: np.ndarray, points: np.ndarray) -> np.ndarray:
    """What the point bound bounds, per sample: the segment from its component's mean
    ``starts [N, 3]`` to the point ``points [N, 3]`` crosses the mesh, or (closed rules)
    the point is not on the free side. -> bool ``[N]``."""
    out = env.segments_cross(starts, points)
    if env.is_closed:
        out |= ~env.inside(points)
    return out


def _sample_mixtures(
    gmm: Any,
    env: Environment,
    n_samples: int,
    rng: np.random.Generator,
    whitened: Callable[[np.random.Generator, int], tuple[np.ndarray, Any]],
) -> np.ndarray:
    """Values ``[B, n]`` of ``n`` points drawn for each of the ``B`` mixtures.

    Each point's component is drawn from the weights; ``whitened(rng, m)`` returns ``m``
    whitened offsets ``z [m, 3]`` (the point is ``mu + U^-1 z``) and their values ``[m]``
    (or one for all); a point's value counts where it is outside free space
    (:func:`_outside_free_space`), 0 elsewhere.
    """
    n_samples = _positive_int("n_samples", n_samples)
    w, mu, u = mixture_arrays(gmm)
    check_environment(env)
    u_inv = solve_triangular_batch(u.reshape(-1, 3, 3)).reshape(u.shape)
    values = np.zeros((len(w), n_samples))
    rows_per_call = max(_POINTS_PER_CALL // n_samples, 1)
    for start in range(0, len(w), rows_per_call):
        rows = np.arange(start, min(start + rows_per_call, len(w)))
        counts = rng.multinomial(n_samples, w[rows] / w[rows].sum(axis=1, keepdims=True))
        row = np.repeat(rows, n_samples)
        comp = np.repeat(np.tile(np.arange(w.shape[1]), len(rows)), counts.reshape(-1))
        z, value = whitened(rng, len(row))
        starts = mu[row, comp]
        points = starts + np.einsum("nij,nj->ni", u_inv[row, comp], z)  # U^-1 z ~ N(0, Sigma)
        hit = _outside_free_space(env, starts, points)
        values[rows] = np.where(hit, value, 0.0).reshape(len(rows), n_samples)
    return values


def monte_carlo_point_hits(
    gmm: Any,
    env: Environment,
    n_samples: int = 10_000,
    *,
    seed: int | np.random.SeedSequence | None = 0,
) -> np.ndarray:
    """Plain Monte Carlo: of ``n_samples`` points drawn from each mixture, how many lie
    outside free space (as :func:`point_bound` counts them).

    Args:
        gmm: mixtures of batch ``B`` (robot-base frame, metres).
        env: the environment.
        n_samples: points per mixture.
        seed: seeds the points.

    Returns:
        ``[B]`` int64 hit counts, each ``Binomial(n_samples, p_b)`` for the probability
        ``p_b`` that the point bound bounds.
    """

    def nominal(rng: np.random.Generator, m: int) -> tuple[np.ndarray, float]:
        return rng.standard_normal((m, 3)), 1.0

    n = _positive_int("n_samples", n_samples)
    values = _sample_mixtures(gmm, env, n, np.random.default_rng(seed), nominal)
    return values.sum(axis=1).round().astype(np.int64)


def monte_carlo_point_probability(
    gmm: Any,
    env: Environment,
    n_samples: int = 10_000,
    *,
    seed: int | np.random.SeedSequence | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Plain Monte Carlo estimate of the probability that a point drawn from the mixture
    lies outside free space (:func:`monte_carlo_point_hits` / ``n_samples``).

    Returns:
        ``(estimate [B], standard_error [B])``, the binomial ``sqrt(p (1 - p) / n)``.
    """
    n = _positive_int("n_samples", n_samples)
    estimate = monte_carlo_point_hits(gmm, env, n, seed=seed) / n
    return estimate, np.sqrt(estimate * (1 - estimate) / n)


def importance_point_probability(
    gmm: Any,
    env: Environment,
    n_samples: int = 10_000,
    *,
    scale: float = 2.5,
    defensive: float = 0.2,
    seed: int | np.random.SeedSequence | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Importance-sampling estimate of the probability that a point drawn from the
    mixture lies outside free space, for small probabilities.

    A point's component ``i`` is drawn from the weights, its whitened offset ``z`` from
    the defensive proposal ``q = defensive N(0, I) + (1 - defensive) N(0, scale^2 I)``,
    and it counts ``phi(z) / q(z) = 1 / (defensive + (1 - defensive) scale^-3
    exp(|z|^2 (1 - scale^-2) / 2))`` (at most ``1 / defensive``) when it is outside
    free space. The mean of the counts is unbiased; the variance is ~60 times smaller
    than plain sampling's at ``p = 1e-4`` for the defaults and a plane (13 instead of 100
    relative standard deviations per sample).

    Args:
        gmm: mixtures of batch ``B`` (robot-base frame, metres).
        env: the environment.
        n_samples: points per mixture.
        scale: widening of the proposal's wide part, > 1.
        defensive: share of the nominal component in the proposal, in (0, 1] (1: plain
            sampling).
        seed: seeds the points.

    Returns:
        ``(estimate [B], standard_error [B])``: the mean weight of the points outside and
        the sample standard deviation of the weights over ``sqrt(n_samples)``.
    """
    if not isinstance(scale, int | float | np.number) or not (np.isfinite(scale) and scale > 1):
        raise ValueError(f"scale={scale!r}: expected a number > 1")
    if not isinstance(defensive, int | float | np.number) or not 0 < defensive <= 1:
        raise ValueError(f"defensive={defensive!r}: expected a number in (0, 1]")
    wide = 1.0 - float(defensive)

    def proposal(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
        z = rng.standard_normal((m, 3))
        z[rng.random(m) < wide] *= scale
        exponent = 0.5 * np.einsum("ni,ni->n", z, z) * (1.0 - scale**-2)
        with np.errstate(over="ignore"):  # far out: weight 0
            weight = 1.0 / (defensive + wide * scale**-3 * np.exp(exponent))
        return z, weight

    n = _positive_int("n_samples", n_samples)
    values = _sample_mixtures(gmm, env, n, np.random.default_rng(seed), proposal)
    estimate = values.mean(axis=1)
    stderr = values.std(axis=1, ddof=1) / np.sqrt(n) if n > 1 else np.full(len(values), np.inf)
    return estimate, stderr
