"""Shape accuracy of a predicted mixture: centreline errors and set distances.

**Predicted mean shape.** Samples of the mixture are projected onto the true backbone
polyline, which gives each sample an arc length s in [0, L]; [0, L] is cut into
``n_bins`` equal bins and the predicted mean shape is the centroid of the samples in
each bin. Its error in a bin is the distance from that centroid to the true backbone
at the mean arc length of the bin's samples. Why this and not the component means:
it is defined for every K (K = 1 has a single mean but still a shape), it uses the
whole distribution (overlapping or wide components count by their mass), and the
same estimator applies unchanged to baselines and to the captured cloud itself.

- ``backbone_error``: mean of the bin errors over the populated bins (a bin needs
  ``min_count`` samples).
- ``tip_error``: the error of the distal bin; when the distal bin is empty (the
  predicted body is too short), the distance from the most distal populated bin's
  centroid to the true tip, so a short prediction is penalised by its shortfall.

The captured points lie on the visible surface of the body, not on its axis, so a
slice's centroid sits up to about a body radius off the backbone. The same estimator
applied to the captured cloud (``cloud_*`` in ``ShapeAccuracy``) shows that floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from tdcr_mdn.evaluation._arrays import (
    Clouds,
    CloudSet,
    as_backbones,
    as_points,
    check_mixture,
    check_positive_int,
    make_generator,
)
from tdcr_mdn.models import GaussianMixture

_BLOCK = 2_000_000  # entries of a pairwise block


def _as_polyline(backbone: Any, name: str = "backbone") -> np.ndarray:
    poly = as_points(backbone, name, min_points=2)
    if np.linalg.norm(np.diff(poly, axis=0), axis=1).sum() <= 0:
        raise ValueError(f"{name}: has zero length")
    return poly


def project_onto_polyline(points: Any, polyline: Any) -> tuple[np.ndarray, np.ndarray]:
    """Closest points on a polyline and their arc lengths.

    Args:
        points: ``[n, 3]`` m.
        polyline: ``[S, 3]`` m, nodes in order from base to tip.

    Returns:
        ``(arc_length [n] m, closest [n, 3] m)``, exact per segment.
    """
    pts = as_points(points, "points")
    poly = _as_polyline(polyline, "polyline")
    start, seg = poly[:-1], np.diff(poly, axis=0)  # [S-1, 3]
    seg_len2 = (seg**2).sum(axis=1)
    seg_len = np.sqrt(seg_len2)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    safe_len2 = np.where(seg_len2 > 0, seg_len2, 1.0)
    arc = np.empty(len(pts))
    closest = np.empty_like(pts)
    chunk = max(1, _BLOCK // len(seg))
    for i0 in range(0, len(pts), chunk):
        p = pts[i0 : i0 + chunk, None, :]  # [c, 1, 3]
        t = np.clip(((p - start) * seg).sum(-1) / safe_len2, 0.0, 1.0)  # [c, S-1]
        foot = start + t[..., None] * seg
        j = ((p - foot) ** 2).sum(-1).argmin(axis=1)
        rows = np.arange(len(j))
        arc[i0 : i0 + chunk] = cum[j] + t[rows, j] * seg_len[j]
        closest[i0 : i0 + chunk] = foot[rows, j]
    return arc, closest


def point_at_arc_length(polyline: Any, arc_length: Any) -> np.ndarray:
    """Linear interpolation of a polyline ``[S, 3]`` at arc lengths ``[n]`` m -> ``[n, 3]``."""
    poly = _as_polyline(polyline, "polyline")
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    s = np.clip(np.asarray(arc_length, dtype=np.float64), 0.0, cum[-1])
    return np.stack([np.interp(s, cum, poly[:, d]) for d in range(3)], axis=-1)


@dataclass(frozen=True)
class Centreline:
    """Centroids of points binned by arc length along a reference backbone.

    Attributes:
        bin_index: ``[J]`` indices (of ``n_bins``) of the populated bins.
        arc_length: ``[J]`` m, mean projected arc length of each bin's points.
        centroids: ``[J, 3]`` m.
        counts: ``[J]`` points per populated bin.
        n_bins: number of bins over ``[0, length]``.
        length: arc length of the reference backbone, m.
    """

    bin_index: np.ndarray
    arc_length: np.ndarray
    centroids: np.ndarray
    counts: np.ndarray
    n_bins: int
    length: float


def binned_centreline(
    points: Any, backbone: Any, *, n_bins: int = 20, min_count: int = 10
) -> Centreline:
    """Centroid of ``points [n, 3]`` m per arc-length bin of ``backbone [S, 3]`` m.

    Bins with fewer than ``min_count`` points are left out.
    """
    n_bins = check_positive_int(n_bins, "n_bins")
    min_count = check_positive_int(min_count, "min_count")
    poly = _as_polyline(backbone)
    arc, _ = project_onto_polyline(points, poly)
    pts = as_points(points, "points")
    length = float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
    which = np.minimum((arc / length * n_bins).astype(np.int64), n_bins - 1)
    counts = np.bincount(which, minlength=n_bins)
    keep = np.flatnonzero(counts >= min_count)
    sums = np.stack([np.bincount(which, weights=pts[:, d], minlength=n_bins) for d in range(3)], 1)
    arc_sums = np.bincount(which, weights=arc, minlength=n_bins)
    return Centreline(
        bin_index=keep,
        arc_length=arc_sums[keep] / counts[keep],
        centroids=sums[keep] / counts[keep, None],
        counts=counts[keep],
        n_bins=n_bins,
        length=length,
    )


@dataclass(frozen=True)
class ShapeError:
    """Errors of one predicted mean shape against one true backbone (metres).

    Attributes:
        tip_error: see the module docstring.
        backbone_error: mean over populated bins of the centroid-to-backbone distance.
        bin_errors: ``[J]`` per populated bin.
        arc_length_coverage: fraction of the ``n_bins`` that are populated.
    """

    tip_error: float
    backbone_error: float
    bin_errors: np.ndarray
    arc_length_coverage: float


def shape_error(points: Any, backbone: Any, *, n_bins: int = 20, min_count: int = 10) -> ShapeError:
    """Tip and mean backbone error of the mean shape of ``points [n, 3]`` m (e.g. mixture
    samples) against the true ``backbone [S, 3]`` m."""
    poly = _as_polyline(backbone)
    line = binned_centreline(points, poly, n_bins=n_bins, min_count=min_count)
    if len(line.bin_index) == 0:
        raise ValueError(
            f"points: no arc-length bin holds min_count={min_count} points "
            f"({len(np.asarray(points))} points, {n_bins} bins); use more points or fewer bins"
        )
    reference = point_at_arc_length(poly, line.arc_length)
    errors = np.linalg.norm(line.centroids - reference, axis=1)
    if line.bin_index[-1] == n_bins - 1:
        tip = float(errors[-1])
    else:
        tip = float(np.linalg.norm(line.centroids[-1] - poly[-1]))
    return ShapeError(
        tip_error=tip,
        backbone_error=float(errors.mean()),
        bin_errors=errors,
        arc_length_coverage=len(line.bin_index) / n_bins,
    )


def chamfer_distance(a: Any, b: Any) -> float:
    """Symmetric Chamfer distance between point sets ``a [n, 3]`` and ``b [m, 3]`` (m).

    ``0.5 * (mean_i min_j |a_i - b_j| + mean_j min_i |a_i - b_j|)``: the mean
    nearest-neighbour distance, averaged over both directions (not squared).
    """
    pa, pb = as_points(a, "a"), as_points(b, "b")
    d_ab, _ = cKDTree(pb).query(pa)
    d_ba, _ = cKDTree(pa).query(pb)
    return 0.5 * (float(d_ab.mean()) + float(d_ba.mean()))


def _mean_pairwise_distance(a: np.ndarray, b: np.ndarray) -> float:
    total = 0.0
    chunk = max(1, _BLOCK // len(b))
    for i0 in range(0, len(a), chunk):
        total += float(cdist(a[i0 : i0 + chunk], b).sum())
    return total / (len(a) * len(b))


def energy_distance(a: Any, b: Any) -> float:
    """Energy distance between point sets ``a [n, 3]`` and ``b [m, 3]`` (metres).

    ``2 E|X - Y| - E|X - X'| - E|Y - Y'|`` with Euclidean distances and all pairs
    (V-statistic, Székely & Rizzo): zero iff the two empirical distributions are
    equal, never negative (clipped at 0 against round-off).
    """
    pa, pb = as_points(a, "a"), as_points(b, "b")
    value = (
        2.0 * _mean_pairwise_distance(pa, pb)
        - _mean_pairwise_distance(pa, pa)
        - _mean_pairwise_distance(pb, pb)
    )
    return max(value, 0.0)


@dataclass(frozen=True)
class ShapeAccuracy:
    """Shape metrics per configuration, metres (``[B]`` each).

    Attributes:
        tip_error, backbone_error, arc_length_coverage: of the mixture's mean shape
            (``shape_error`` on its samples) against the true backbone.
        chamfer, energy: between mixture samples and the captured cloud (equal sizes).
        cloud_tip_error, cloud_backbone_error: the same estimator on the captured cloud:
            the floor set by surface offset, occlusion and trial-to-trial spread.
    """

    tip_error: np.ndarray
    backbone_error: np.ndarray
    arc_length_coverage: np.ndarray
    chamfer: np.ndarray
    energy: np.ndarray
    cloud_tip_error: np.ndarray
    cloud_backbone_error: np.ndarray

    def to_metrics(self) -> dict[str, float]:
        """Means (and medians of the errors) over configurations, keys relative to a stage."""
        out: dict[str, float] = {}
        for name in (
            "tip_error",
            "backbone_error",
            "chamfer",
            "energy",
            "cloud_tip_error",
            "cloud_backbone_error",
        ):
            values = getattr(self, name)
            out[f"shape/{name}"] = float(values.mean())
            out[f"shape/{name}_median"] = float(np.median(values))
        out["shape/arc_length_coverage"] = float(self.arc_length_coverage.mean())
        return out


def shape_accuracy(
    gmm: GaussianMixture,
    x: Clouds,
    backbones: Any,
    *,
    mask: Any = None,
    n_samples: int = 2048,
    n_bins: int = 20,
    min_count: int = 10,
    seed: int = 0,
) -> ShapeAccuracy:
    """Shape metrics of a batch of mixtures against true backbones and captured clouds.

    Args:
        gmm: batch of ``B`` mixtures (metres).
        x: captured clouds, ``[B, N, 3]`` m with ``mask``, or a list of ``[n_i, 3]`` m.
        backbones: true backbones ``[B, S, 3]`` m, or ``[B, M, S, 3]`` (one per trial:
            their node-wise mean is used).
        n_samples: samples per mixture. Chamfer and energy distances compare
            ``min(n_samples, n_i)`` samples with as many captured points (a seeded
            subsample), because the Chamfer distance depends on the set sizes.
        n_bins, min_count: arc-length bins, as ``shape_error``.
        seed: seeds the sampler and the subsampling.
    """
    gmm = check_mixture(gmm)
    n_samples = check_positive_int(n_samples, "n_samples")
    clouds = CloudSet(x, mask, batch_size=gmm.batch_size)
    true = as_backbones(backbones, batch_size=gmm.batch_size)
    samples = gmm.sample(n_samples, generator=make_generator(seed)).numpy()
    rng = np.random.default_rng(seed)
    fields: dict[str, list[float]] = {name: [] for name in ShapeAccuracy.__dataclass_fields__}
    for b, cloud in enumerate(clouds):
        model_err = shape_error(samples[b], true[b], n_bins=n_bins, min_count=min_count)
        cloud_err = shape_error(cloud, true[b], n_bins=n_bins, min_count=min_count)
        m = min(n_samples, len(cloud))
        sub = cloud[rng.choice(len(cloud), size=m, replace=False)]
        fields["tip_error"].append(model_err.tip_error)
        fields["backbone_error"].append(model_err.backbone_error)
        fields["arc_length_coverage"].append(model_err.arc_length_coverage)
        fields["chamfer"].append(chamfer_distance(samples[b, :m], sub))
        fields["energy"].append(energy_distance(samples[b, :m], sub))
        fields["cloud_tip_error"].append(cloud_err.tip_error)
        fields["cloud_backbone_error"].append(cloud_err.backbone_error)
    return ShapeAccuracy(**{k: np.asarray(v) for k, v in fields.items()})
