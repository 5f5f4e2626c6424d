"""From a point cloud back to the actuation: the effective tendon displacements of a capture.

A capture is one realised shape of the robot seen by the depth cameras. Its *effective*
displacements are those whose Cosserat body best explains the cloud; hysteresis makes them
differ from the commanded ones by a few tenths of a millimetre::

    fit = fit_actuation(robot, clouds, commanded)    # clouds: B arrays [n_b, 3] m
    fit.effective                                    # [B, T] m

The body is a union of solid pieces, each a segment swept by a disc (:class:`BodyPieces`):
the backbone tube as a capsule chain of radius ``backbone_radius`` around the chords of the
body mesh's rings (the solved shape, sub-sampled with the solver's own strain interpolation),
flat at the base and at the tip like the mesh (a capsule's round tip would stand 2 mm proud
of the tip disk), and one flat cylinder per separator disk.

What a cloud determines: the differential displacements (what bends the robot) to a few
hundredths of a millimetre, but the tendons' common mode, which compresses the backbone and
which only the disks' faces see, only to 0.1-0.3 mm (1 mm noise, 512 points); on the
simulated lab's captures its depth noise near the thin disks also biases it, by about
+0.13 mm. Slack tendons are not seen at all (``ActuationFit.effective``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from tdcr_mdn.robot.robot import RodSolution, TendonRobot

_DTYPE = torch.float64
LOSSES = ("cauchy", "huber")
# Point-piece pairs per block of the full distance evaluation (a few MB per temporary).
_BLOCK_ELEMENTS = 1 << 20
# Residuals within this multiple of the robust scale count as inliers in ``residual_rms``.
INLIER_SCALES = 3.0
_NO_END = -1.0  # m: axial distance of an end that is round (never the larger one)


@dataclass
class BodyPieces:
    """The body as ``P`` solid pieces per shape: the points within ``radius`` of a segment,
    each end of it either round (a capsule end) or flat (cut by a plane through the end
    point; beyond it and, inside, near it the piece is a flat-ended cylinder).

    Attributes:
        starts: ``[B, P, 3]`` m, first end point of each segment, base frame.
        axes: ``[B, P, 3]`` unit direction from the first end point to the second.
        lengths: ``[B, P]`` m, segment lengths.
        radii: ``[P]`` m.
        flat_start, flat_end: ``[P]`` bool, the end is flat.
        start_normals, end_normals: ``[B, P, 3]`` unit normals of the end planes, pointing
            along the segment (used where the end is flat).
        tilted: the pieces whose end normals are not their axes (the tube's two ends, cut
            square to the backbone's tangent like the mesh's end caps).
        n_tube: the first ``n_tube`` pieces are the tube's (capsules but for its two flat
            ends), the others disks (square flat-ended cylinders).
    """

    starts: torch.Tensor
    axes: torch.Tensor
    lengths: torch.Tensor
    radii: torch.Tensor
    flat_start: torch.Tensor
    flat_end: torch.Tensor
    start_normals: torch.Tensor
    end_normals: torch.Tensor
    tilted: tuple[int, ...]
    n_tube: int

    def _pick(self, per_shape: Any, per_piece: Any, n_tube: int | None = None) -> BodyPieces:
        """A selection: ``per_shape`` applied to the ``[B, P, ...]`` fields, ``per_piece``
        to the ``[P]`` ones (``tilted`` and ``n_tube`` only kept for whole rows)."""
        keep = n_tube is None
        return BodyPieces(
            **{f: per_shape(getattr(self, f)) for f in _PER_SHAPE},
            **{f: per_piece(getattr(self, f)) for f in _PER_PIECE},
            tilted=self.tilted if keep else (),
            n_tube=self.n_tube if keep else n_tube,
        )

    def rows(self, rows: slice) -> BodyPieces:
        """The pieces of the shapes ``rows``."""
        return self._pick(lambda x: x[rows], lambda x: x)

    def column(self, k: int) -> BodyPieces:
        """Piece ``k`` of every shape, shaped to broadcast against ``[B, N]`` points."""
        return self._pick(lambda x: x[:, k : k + 1], lambda x: x[k], 0)

    def gather(self, index: torch.Tensor) -> BodyPieces:
        """Piece ``index[b, n]`` of shape ``b``: fields ``[B, N, ...]``."""

        def per_shape(x: torch.Tensor) -> torch.Tensor:
            if x.dim() == 2:
                return torch.gather(x, 1, index)
            return torch.gather(x, 1, index[..., None].expand(-1, -1, x.shape[-1]))

        return self._pick(per_shape, lambda x: x[index], 0)


_PER_SHAPE = ("starts", "axes", "lengths", "start_normals", "end_normals")
_PER_PIECE = ("radii", "flat_start", "flat_end")


def body_pieces(robot: TendonRobot, solution: RodSolution) -> BodyPieces:
    """The pieces of the body of every shape in ``solution`` (NaN where unconverged):
    the tube's ``R - 1`` ring chords, then the disks."""
    rings, ring_rotations = robot.mesh.ring_poses(
        solution.positions, solution.rotations, solution.strains, solution.arc_length
    )
    chord = rings[:, 1:] - rings[:, :-1]
    length = torch.linalg.vector_norm(chord, dim=-1)
    disk_centres, disk_rotations = robot.disk_poses(solution)
    n_tube, n_disks = chord.shape[1], disk_centres.shape[1]
    disk_axes = disk_rotations[..., 2]
    half = 0.5 * robot.disk_thickness
    B = rings.shape[0]
    flat_start = torch.zeros(n_tube + n_disks, dtype=torch.bool)
    flat_end = flat_start.clone()
    flat_start[0] = flat_end[n_tube - 1] = True
    flat_start[n_tube:] = flat_end[n_tube:] = True
    radii = torch.cat(
        (
            torch.full((n_tube,), robot.backbone_radius, dtype=_DTYPE),
            torch.full((n_disks,), robot.disk_radius, dtype=_DTYPE),
        )
    )
    axes = torch.cat((chord / length[..., None], disk_axes), 1)
    start_normals, end_normals = axes.clone(), axes.clone()
    start_normals[:, 0] = ring_rotations[:, 0, :, 2]
    end_normals[:, n_tube - 1] = ring_rotations[:, -1, :, 2]
    return BodyPieces(
        starts=torch.cat((rings[:, :-1], disk_centres - half * disk_axes), 1),
        axes=axes,
        lengths=torch.cat((length, torch.full((B, n_disks), 2.0 * half, dtype=_DTYPE)), 1),
        radii=radii,
        flat_start=flat_start,
        flat_end=flat_end,
        start_normals=start_normals,
        end_normals=end_normals,
        tilted=(0, n_tube - 1),
        n_tube=n_tube,
    )


def _dot(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Dot products over the last axis (of length 3), broadcast (einsum: 3x faster than a
    product and a sum over so short an axis)."""
    return torch.einsum("...k,...k->...", x, y)


def _piece_sdf(points: torch.Tensor, one: BodyPieces) -> torch.Tensor:
    """Signed distance (m, negative inside) of ``points [..., 3]`` to the pieces ``one``,
    whose fields broadcast against them.

    Beyond a round end the distance runs to the end point (a capsule). A flat end cuts the
    piece with the plane through the end point normal to its end normal; beyond that plane
    the radial distance is taken from the normal's line, so the distance there is the one to
    the end cap. Exact but for the rim of a tilted end (the tube's ends, tilted from their
    chords by half a chord's bending), which is rounded as if square.
    """
    v = points - one.starts
    end = v - one.lengths[..., None] * one.axes
    axial = _dot(v, one.axes)
    start_cut, end_cut = -_dot(v, one.start_normals), _dot(end, one.end_normals)
    dist_sq = _dot(v, v)
    radial_sq = torch.where(
        one.flat_start & (start_cut > 0),
        dist_sq - start_cut**2,
        torch.where(one.flat_end & (end_cut > 0), _dot(end, end) - end_cut**2, dist_sq - axial**2),
    )
    before = torch.where(one.flat_start, 0.0, axial.clamp_max(0.0))
    beyond = torch.where(one.flat_end, 0.0, (axial - one.lengths).clamp_min(0.0))
    dr = torch.sqrt(radial_sq.clamp_min(0.0) + before**2 + beyond**2) - one.radii
    dy = torch.maximum(
        torch.where(one.flat_start, start_cut, _NO_END), torch.where(one.flat_end, end_cut, _NO_END)
    )
    outside = torch.hypot(dr.clamp_min(0.0), dy.clamp_min(0.0))
    return outside + torch.maximum(dr, dy).clamp_max(0.0)


def _nearest_piece(points: torch.Tensor, body: BodyPieces) -> tuple[torch.Tensor, torch.Tensor]:
    """Union signed distance ``[b, N]`` m (minimum over the pieces) and its argmin ``[b, N]``.

    The short forms of :func:`_piece_sdf` for capsules (the tube) and square flat-ended
    cylinders (the disks); the tube's two tilted end pieces are then recomputed in full.
    """
    a, u = body.starts, body.axes
    au = _dot(a, u)  # [b, P]
    a2 = _dot(a, a)
    q2 = _dot(points, points)  # [b, N]
    axial = points @ u.transpose(1, 2) - au[:, None]  # [b, N, P]
    radial_sq = q2[..., None] - 2.0 * points @ a.transpose(1, 2) + a2[:, None] - axial**2
    length = body.lengths[:, None]  # [b, 1, P]
    n = body.n_tube
    t, ell = axial[..., :n], length[..., :n]
    over = t - torch.minimum(t.clamp_min(0.0), ell)  # beyond the end points
    tube = torch.sqrt((radial_sq[..., :n] + over**2).clamp_min(0.0)) - body.radii[:n]
    half = 0.5 * length[..., n:]
    dr = torch.sqrt(radial_sq[..., n:].clamp_min(0.0)) - body.radii[n:]
    dy = (axial[..., n:] - half).abs() - half
    disks = torch.hypot(dr.clamp_min(0.0), dy.clamp_min(0.0)) + torch.maximum(dr, dy).clamp_max(0.0)
    sdf = torch.cat((tube, disks), -1)
    for k in body.tilted:
        sdf[..., k] = _piece_sdf(points, body.column(k))
    return sdf.min(-1)


def _blocked_sdf(points: torch.Tensor, body: BodyPieces) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`_nearest_piece` in blocks of shapes, so temporaries stay small."""
    B, N = points.shape[:2]
    step = max(1, _BLOCK_ELEMENTS // max(1, N * body.radii.numel()))
    sdf = torch.empty(B, N, dtype=_DTYPE)
    index = torch.empty(B, N, dtype=torch.int64)
    for i in range(0, B, step):
        sl = slice(i, i + step)
        sdf[sl], index[sl] = _nearest_piece(points[sl], body.rows(sl))
    return sdf, index


def _sdf_of(points: torch.Tensor, body: BodyPieces, index: torch.Tensor) -> torch.Tensor:
    """Signed distance ``[B, N]`` m of each point to one given piece ``index[b, n]``."""
    return _piece_sdf(points, body.gather(index))


def _array(x: Any, name: str, shape: tuple[int | None, ...], what: str) -> torch.Tensor:
    """``x`` as a float64 tensor of ``shape`` (None: any size >= 1), finite, or a ValueError
    naming ``name`` and the expected ``what``."""
    x = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x).to(_DTYPE)
    if x.dim() != len(shape) or any(
        n == 0 or (want is not None and n != want) for n, want in zip(x.shape, shape, strict=True)
    ):
        raise ValueError(f"{name}: expected {what}, got shape {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name}: must be finite")
    return x


def body_signed_distance(robot: TendonRobot, solution: RodSolution, points: Any) -> torch.Tensor:
    """Signed distance ``[B, N]`` m from each point to the body of each solved shape.

    The minimum of the pieces' exact signed distances (tube chords, disks): outside the body
    the exact distance to its surface; inside, minus the depth below the surface of the piece
    the point is deepest in (a lower bound on the depth below the union's surface).

    Args:
        robot: the robot ``solution`` was solved with.
        solution: ``B`` solved shapes (NaN distances where a shape did not converge).
        points: ``[B, N, 3]`` m, base frame: the points of shape ``b`` in row ``b``.
    """
    B = solution.batch_size
    points = _array(points, "points", (B, None, 3), f"[B={B}, N, 3] m, one row per shape")
    with torch.no_grad():
        return _blocked_sdf(points, body_pieces(robot, solution))[0]


def body_distance(robot: TendonRobot, solution: RodSolution, points: Any) -> torch.Tensor:
    """Distance ``[B, N]`` m from each point to the body surface of each solved shape.

    The absolute value of :func:`body_signed_distance`: exact outside the body, the depth
    below the surface of the deepest piece inside it.
    """
    return body_signed_distance(robot, solution, points).abs()


# ----------------------------------------------------------------------------- the fit
@dataclass
class ActuationFit:
    """Effective displacements fitted to ``B`` captures (numpy arrays, float64 or bool).

    Attributes:
        effective: ``[B, T]`` m, the fitted effective displacements. Where a tendon is slack
            in the fitted shape (``taut`` False) the cloud does not determine its value (any
            displacement up to the one that makes it just taut gives the same shape): it is
            reported as the value of that range nearest the commanded displacement.
        residual_rms: ``[B]`` m, RMS signed point-to-body distance at the fit over the inlier
            points (``|distance| <= INLIER_SCALES * robust_scale``).
        inlier_fraction: ``[B]``, the share of the used points that are inliers.
        converged: ``[B]`` bool: the Gauss-Newton step fell to ``step_tolerance`` within
            ``iterations`` and the rod solver converged at the fit.
        n_points: ``[B]`` points used (the cloud, subsampled to at most ``max_points``).
        iterations: ``[B]`` Levenberg-Marquardt iterations taken.
        cost: ``[B]`` m^2, the robust cost at the fit (sum over the points used).
        taut: ``[B, T]`` bool, tendon tension > 0 in the fitted shape.
        covariance: ``[B, T, T]`` m^2, the estimated covariance of ``effective`` from the
            cloud's scatter about the fitted body (0 for slack tendons): the fit's own
            noise, to deconvolve when learning the spread of ``effective``. It does not
            include sensor biases (see the module docstring).
        solution: the rod solution at ``effective``.
    """

    effective: np.ndarray
    residual_rms: np.ndarray
    inlier_fraction: np.ndarray
    converged: np.ndarray
    n_points: np.ndarray
    iterations: np.ndarray
    cost: np.ndarray
    taut: np.ndarray
    covariance: np.ndarray
    solution: RodSolution


def robust_loss(residual: torch.Tensor, scale: float, loss: str) -> torch.Tensor:
    """``rho(r)`` m^2: Cauchy ``c^2/2 log(1 + (r/c)^2)`` or Huber (quadratic within ``c``)."""
    if loss == "cauchy":
        return 0.5 * scale**2 * torch.log1p((residual / scale) ** 2)
    a = residual.abs()
    return torch.where(a <= scale, 0.5 * residual**2, scale * a - 0.5 * scale**2)


def _irls_weight(residual: torch.Tensor, scale: float, loss: str) -> torch.Tensor:
    """``rho'(r) / r``: the weight of each residual in the Gauss-Newton normal equations."""
    if loss == "cauchy":
        return 1.0 / (1.0 + (residual / scale) ** 2)
    return (scale / residual.abs().clamp_min(1e-300)).clamp_max(1.0)


def subsample_clouds(
    clouds: Sequence[Any], max_points: int, seed: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pad the clouds into ``[B, N, 3]`` m (N <= max_points) with a mask ``[B, N]``.

    A cloud of more than ``max_points`` points is subsampled without replacement with
    ``numpy.random.default_rng(seed)`` (one draw per cloud, in order).
    """
    rng = np.random.default_rng(seed)
    picked = []
    for b, cloud in enumerate(clouds):
        arr = np.asarray(cloud)
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
            raise ValueError(f"clouds[{b}]: expected a non-empty [n, 3] array, got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"clouds[{b}]: points must be finite")
        if len(arr) > max_points:
            arr = arr[np.sort(rng.choice(len(arr), max_points, replace=False))]
        picked.append(arr.astype(np.float64))
    n = max(len(a) for a in picked)
    points = np.zeros((len(picked), n, 3))
    mask = np.zeros((len(picked), n), dtype=bool)
    for b, arr in enumerate(picked):
        points[b, : len(arr)], mask[b, : len(arr)] = arr, True
        points[b, len(arr) :] = arr[0]  # padding: a real point, weight 0
    return torch.from_numpy(points), torch.from_numpy(mask)


@dataclass
class _State:
    """The accepted iterate of every capture."""

    effective: torch.Tensor  # [B, T] m
    solution: RodSolution
    residual: torch.Tensor  # [B, N] m, signed distances
    nearest: torch.Tensor  # [B, N] piece index
    cost: torch.Tensor  # [B] m^2

    def rows(self, rows: torch.Tensor) -> _State:
        return _State(
            self.effective[rows], self.solution[rows], self.residual[rows], self.nearest[rows],
            self.cost[rows],
        )  # fmt: skip

    def update(self, index: torch.Tensor, other: _State) -> None:
        """Take ``other``'s rows (a state of the captures ``index``)."""
        for name in ("effective", "residual", "nearest", "cost"):
            getattr(self, name)[index] = getattr(other, name)
        for name, value in vars(self.solution).items():
            if name not in ("arc_length", "strain_arc_length"):  # shared by all shapes
                value[index] = getattr(other.solution, name)


@dataclass
class _Problem:
    robot: TendonRobot
    points: torch.Tensor  # [B, N, 3] m
    mask: torch.Tensor  # [B, N]
    commanded: torch.Tensor  # [B, T] m
    scale: float
    loss: str
    difference_step: float

    def evaluate(self, effective: torch.Tensor, index: torch.Tensor, init: Any) -> _State:
        """Solve the captures ``index`` at ``effective`` and measure their clouds.

        A slack tendon's displacement does not change the shape: it is moved to the value
        nearest the commanded one that leaves the shape as it is (the command itself, or the
        displacement at which the tendon just becomes taut).
        """
        sol = self.robot.solve_displacements(effective, init=init, check_limits=False)
        slack = sol.tensions <= 0.0
        canonical = torch.minimum(self.commanded[index], sol.displacements)
        effective = torch.where(slack & sol.converged[:, None], canonical, effective)
        residual, nearest = _blocked_sdf(self.points[index], body_pieces(self.robot, sol))
        rho = robust_loss(residual, self.scale, self.loss) * self.mask[index]
        cost = torch.where(sol.converged, rho.sum(-1), torch.inf)
        return _State(effective, sol, residual, nearest, cost)

    def jacobian(self, state: _State, index: torch.Tensor) -> torch.Tensor:
        """``[b, N, T]``: forward differences of each point's signed distance.

        Each point keeps the piece it is nearest to at ``state`` (the derivative of a
        minimum is that of its active piece), and every tendon's perturbed shape is solved
        in one batch, warm-started from ``state``.
        """
        b, T = state.effective.shape
        h = self.difference_step
        shifted = state.effective[:, None, :] + h * torch.eye(T, dtype=_DTYPE)  # [b, T, T]
        init = state.solution[torch.arange(b).repeat_interleave(T)]
        sol = self.robot.solve_displacements(
            shifted.reshape(b * T, T), init=init, check_limits=False
        )
        body = body_pieces(self.robot, sol)
        points = self.points[index].repeat_interleave(T, 0)
        moved = _sdf_of(points, body, state.nearest.repeat_interleave(T, 0)).reshape(b, T, -1)
        jac = (moved - state.residual[:, None]) / h
        return torch.nan_to_num(jac, nan=0.0).transpose(1, 2)  # unconverged: frozen tendon

    def steps(
        self, jac: torch.Tensor, state: _State, index: torch.Tensor, damping: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Levenberg-Marquardt and Gauss-Newton steps ``[b, T]`` m of the reweighted problem.

        The damping adds ``damping * (diag(A) + mean(diag(A)))`` to the normal matrix ``A``:
        Marquardt's scaling plus an isotropic part, so a direction the cloud hardly sees (a
        tendon that is just taut) cannot take a huge step. Both ignore directions whose
        curvature is below ``_UNSEEN`` times the largest one plus the number of points (a
        displacement there moves the body by less than 1e-3 of itself).
        """
        w = _irls_weight(state.residual, self.scale, self.loss) * self.mask[index]
        wj = jac * w[..., None]
        A = wj.transpose(1, 2) @ jac  # [b, T, T]
        g = (wj * state.residual[..., None]).sum(1)  # [b, T]
        diag = torch.diagonal(A, dim1=1, dim2=2)
        # Unseen directions (a slack tendon: a zero column and gradient) stay where they are.
        n = self.mask[index].sum(-1, keepdim=True)
        floor = _UNSEEN * (diag.amax(-1, keepdim=True) + n)
        shift = damping[:, None] * (diag + diag.mean(-1, keepdim=True)) + floor
        damped = -torch.linalg.solve(A + torch.diag_embed(shift), g)
        eye = torch.eye(A.shape[-1], dtype=_DTYPE)
        gauss_newton = -torch.linalg.solve(A + floor[..., None] * eye, g)
        return damped, gauss_newton

    def covariance(self, jac: torch.Tensor, state: _State, taut: torch.Tensor) -> torch.Tensor:
        """``[B, T, T]`` m^2: sandwich covariance ``H^-1 S H^-1`` of the fitted displacements
        (``H = sum psi' J J^T``, ``psi'`` clipped at 0, ``S = sum psi^2 J J^T``) over the taut
        tendons' columns; rows and columns of slack tendons are 0 (the cloud cannot see them)."""
        r, c = state.residual, self.scale
        if self.loss == "cauchy":
            u2 = (r / c) ** 2
            psi, dpsi = r / (1.0 + u2), ((1.0 - u2) / (1.0 + u2) ** 2).clamp_min(0.0)
        else:
            psi, dpsi = r.clamp(-c, c), (r.abs() <= c).to(_DTYPE)
        jac = jac * (taut[:, None, :] & self.mask[..., None])
        slack = torch.diag_embed((~taut).to(_DTYPE))  # an identity block, zeroed below
        H_inv = torch.linalg.inv((jac * dpsi[..., None]).transpose(1, 2) @ jac + slack)
        score = jac * psi[..., None]
        cov = H_inv @ (score.transpose(1, 2) @ score) @ H_inv
        return cov * (taut[:, :, None] & taut[:, None, :])


def fit_actuation(
    robot: TendonRobot,
    clouds: Sequence[Any],
    commanded: Any,
    *,
    max_points: int = 512,
    iterations: int = 30,
    robust_scale: float = 2e-3,
    loss: str = "cauchy",
    max_step: float = 1e-3,
    step_tolerance: float = 5e-6,
    difference_step: float = 1e-6,
    seed: int = 0,
) -> ActuationFit:
    """Fit, per capture, the effective displacements whose body best explains its cloud.

    Minimises ``sum_n rho(sdf_n)`` over each capture's displacements, ``sdf_n`` the signed
    distance of point ``n`` to the body (:func:`body_signed_distance`) and ``rho`` the
    robust loss, by Levenberg-Marquardt on the iteratively reweighted Gauss-Newton problem,
    batched over the captures still iterating: per iteration one rod solve of all tendon
    perturbations (forward-difference Jacobian, only where the last step was taken) and one
    of the trial step, both warm-started. A step is taken where it lowers the cost; a capture
    has converged once its Gauss-Newton step is at most ``step_tolerance``. The rod is solved
    with ``check_limits=False`` (effective displacements may leave the box by the play).

    Args:
        robot: the robot.
        clouds: ``B`` arrays ``[n_b, 3]`` m, base frame, one capture each (outliers allowed).
        commanded: ``[B, T]`` m, the commanded displacements: the start of the fit.
        max_points: points per capture used (seeded subsample without replacement).
        iterations: most Levenberg-Marquardt iterations.
        robust_scale: ``c`` m of the robust loss.
        loss: ``"cauchy"`` (outliers far beyond ``c`` are ignored) or ``"huber"``.
        max_step: largest change of one displacement per iteration, m.
        step_tolerance: convergence threshold on the largest step entry, m.
        difference_step: forward-difference step of the Jacobian, m.
        seed: seed of the subsampling.

    Returns:
        An :class:`ActuationFit`.
    """
    _check_settings(
        max_points=max_points, iterations=iterations, robust_scale=robust_scale, loss=loss,
        max_step=max_step, step_tolerance=step_tolerance, difference_step=difference_step,
    )  # fmt: skip
    T = robot.n_tendons
    commanded = _array(commanded, "commanded", (None, T), f"[B, T={T}] m displacements")
    if len(clouds) != commanded.shape[0]:
        raise ValueError(f"clouds: {len(clouds)} captures, commanded: {commanded.shape[0]} rows")
    points, mask = subsample_clouds(clouds, max_points, seed)
    problem = _Problem(robot, points, mask, commanded, robust_scale, loss, difference_step)
    with torch.no_grad():
        state = problem.evaluate(commanded.clone(), torch.arange(commanded.shape[0]), None)
        converged, taken, jac = _iterate(problem, state, iterations, max_step, step_tolerance)
        return _result(problem, state, converged, taken, jac)


def _check_settings(**settings: Any) -> None:
    for name, value in settings.items():
        if name == "loss" and value not in LOSSES:
            raise ValueError(f"loss={value!r}: allowed {LOSSES}")
        if name in ("max_points", "iterations") and (type(value) is not int or value < 1):
            raise ValueError(f"{name}={value!r}: must be an integer >= 1")
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if name not in ("loss", "max_points", "iterations") and not (number and 0 < value < np.inf):
            raise ValueError(f"{name}={value!r}: must be a positive, finite length in metres")


_START_DAMPING = 1e-3
_UNSEEN = 1e-6  # curvature (per point) below which a direction counts as unseen
_GIVE_UP_DAMPING = 1e8  # no decrease even with steps this damped: stop


def _iterate(
    problem: _Problem, state: _State, iterations: int, max_step: float, tolerance: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Levenberg-Marquardt on ``state`` (updated in place): converged ``[B]``, iterations
    taken ``[B]`` and the Jacobian at the final state ``[B, N, T]``."""
    B, T = state.effective.shape
    done = ~state.solution.converged.clone()  # no start shape: nothing to fit from
    converged = torch.zeros(B, dtype=torch.bool)
    taken = torch.zeros(B, dtype=torch.int64)
    damping = torch.full((B,), _START_DAMPING, dtype=_DTYPE)
    jac = torch.zeros(*problem.points.shape[:2], T, dtype=_DTYPE)
    stale = torch.ones(B, dtype=torch.bool)  # the Jacobian is of an earlier state
    for _ in range(iterations):
        index = (~done).nonzero()[:, 0]
        if index.numel() == 0:
            break
        renew = index[stale[index]]
        if renew.numel():
            jac[renew] = problem.jacobian(state.rows(renew), renew)
            stale[renew] = False
        current = state.rows(index)
        step, gauss_newton = problem.steps(jac[index], current, index, damping[index])
        largest = step.abs().amax(-1)
        step = step * (max_step / largest.clamp_min(max_step))[:, None]
        trial = problem.evaluate(current.effective + step, index, current.solution)
        better = trial.cost < current.cost
        state.update(index[better], trial.rows(better))
        stale[index[better]] = True
        small = gauss_newton.abs().amax(-1) <= tolerance
        damping[index] = torch.where(better, damping[index] / 3.0, damping[index] * 4.0)
        taken[index] += 1
        converged[index] |= small
        done[index] |= small | (damping[index] > _GIVE_UP_DAMPING)
    renew = (stale & state.solution.converged).nonzero()[:, 0]
    if renew.numel():
        jac[renew] = problem.jacobian(state.rows(renew), renew)
    return converged & state.solution.converged, taken, jac


def _result(
    problem: _Problem, state: _State, converged: torch.Tensor, taken: torch.Tensor, jac: Any
) -> ActuationFit:
    mask = problem.mask
    taut = state.solution.tensions > 0.0
    inlier = mask & (state.residual.abs() <= INLIER_SCALES * problem.scale)
    n_in = inlier.sum(-1)
    sq = torch.where(inlier, state.residual, 0.0) ** 2
    arrays = {
        "effective": state.effective,
        "residual_rms": torch.sqrt(sq.sum(-1) / n_in.clamp_min(1)),
        "inlier_fraction": n_in / mask.sum(-1),
        "converged": converged,
        "n_points": mask.sum(-1),
        "iterations": taken,
        "cost": state.cost,
        "taut": taut,
        "covariance": problem.covariance(jac, state, taut),
    }
    return ActuationFit(**{k: v.numpy() for k, v in arrays.items()}, solution=state.solution)
