"""The rotor shaft axis from many markers: the paper's K-means combination and a joint robust fit.

The paper (its section 1.2) fits one axis per marker and combines the N axes with
K-means. Each marker's axis rests on one circle, so short inner circles give poor
directions; :func:`fit_axis_joint` instead fits ONE axis to all markers at once (each
marker its own height along the axis and its own radius), weighting each point by its
uncertainty, with a robust loss and rejection of markers whose residuals stand out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from flapscope.rotor._util import float_list, unit
from flapscope.rotor.circle import MarkerAxis, plane_basis
from flapscope.rotor.errors import FitError
from flapscope.rotor.points import PointTable


@dataclass(frozen=True)
class AxisEstimate:
    """An axis line: unit direction (3,) and a point on it (3,) mm, in the points' frame.

    marker_ids: the markers that define it; method: ``"kmeans"``, ``"mean"`` or ``"joint"``.
    """

    direction: NDArray[np.float64]
    point_mm: NDArray[np.float64]
    marker_ids: tuple[int, ...]
    method: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "direction": float_list(self.direction),
            "point_mm": float_list(self.point_mm),
            "marker_ids": list(self.marker_ids),
            "method": self.method,
        }


@dataclass(frozen=True)
class JointAxisFit:
    """The joint fit of one axis to all markers (see :func:`fit_axis_joint`).

    axis: the fitted line. marker_ids, heights_mm, radii_mm, rms_mm: per kept marker,
    its height along the axis (from the axis point), its radius and the RMS 3D distance
    (mm) of its points from its fitted circle. rejected: (marker_id, reason) pairs.
    sigma_axial_mm / sigma_radial_mm: the noise levels the fit weighted by (median over
    points when covariances were given, robust estimates otherwise).
    """

    axis: AxisEstimate
    marker_ids: tuple[int, ...]
    heights_mm: tuple[float, ...]
    radii_mm: tuple[float, ...]
    rms_mm: tuple[float, ...]
    rejected: tuple[tuple[int, str], ...]
    sigma_axial_mm: float
    sigma_radial_mm: float
    nfev: int
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return {
            "axis": self.axis.to_dict(),
            "markers": [
                {"marker_id": m, "height_mm": h, "radius_mm": r, "rms_mm": e}
                for m, h, r, e in zip(
                    self.marker_ids, self.heights_mm, self.radii_mm, self.rms_mm, strict=True
                )
            ],
            "rejected": [{"marker_id": m, "reason": why} for m, why in self.rejected],
            "sigma_axial_mm": self.sigma_axial_mm,
            "sigma_radial_mm": self.sigma_radial_mm,
            "nfev": self.nfev,
            "notes": list(self.notes),
        }


def kmeans(
    features: ArrayLike, n_clusters: int, *, seed: int = 0, n_init: int = 10, max_iter: int = 100
) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
    """Lloyd's k-means with k-means++ seeding: (labels (n,), centres (k, d), inertia).

    features: (n, d) float. Deterministic for a seed: ``n_init`` seeded restarts, the one
    with the lowest inertia (sum of squared distances to the centres) wins.
    """
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"kmeans: expected (n, d) features with n >= 1, got shape {x.shape}")
    n = x.shape[0]
    k = int(n_clusters)
    if not 1 <= k <= n:
        raise ValueError(f"kmeans: need 1 <= n_clusters <= n ({n}), got {k}")
    rng = np.random.default_rng(seed)
    best_labels = np.zeros(n, dtype=np.int64)
    best_centres = np.zeros((k, x.shape[1]))
    best_inertia = np.inf
    for _ in range(max(1, n_init)):
        centres = np.empty((k, x.shape[1]))
        centres[0] = x[rng.integers(n)]
        d2 = np.sum((x - centres[0]) ** 2, axis=1)
        for c in range(1, k):
            total = float(d2.sum())
            idx = int(rng.choice(n, p=d2 / total)) if total > 0.0 else int(rng.integers(n))
            centres[c] = x[idx]
            d2 = np.minimum(d2, np.sum((x - centres[c]) ** 2, axis=1))
        labels = np.zeros(n, dtype=np.int64)
        for it in range(max_iter):
            dist = np.sum((x[:, None, :] - centres[None, :, :]) ** 2, axis=2)
            new = np.argmin(dist, axis=1).astype(np.int64)
            if it > 0 and np.array_equal(new, labels):
                break
            labels = new
            for c in range(k):
                members = x[labels == c]
                if members.shape[0]:
                    centres[c] = members.mean(axis=0)
        inertia = float(np.sum((x - centres[labels]) ** 2))
        if inertia < best_inertia - 1e-12 * max(1.0, abs(inertia)):
            best_labels, best_centres, best_inertia = labels.copy(), centres.copy(), inertia
    return best_labels, best_centres, float(best_inertia)


def _line_points(axes: Sequence[MarkerAxis], anchor: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each axis line's point closest to ``anchor``: (n, 3) mm."""
    out = np.empty((len(axes), 3))
    for i, a in enumerate(axes):
        out[i] = a.point_mm + float((anchor - a.point_mm) @ a.direction) * a.direction
    return out


def mean_axis(axes: Sequence[MarkerAxis]) -> AxisEstimate:
    """The mean of marker axes: mean (oriented) direction, mean point of the lines near their centres."""
    if not axes:
        raise FitError("too_few_points", "no marker axis to combine")
    direction = unit(np.mean([a.direction for a in axes], axis=0))
    anchor = np.mean([a.point_mm for a in axes], axis=0)
    point = _line_points(axes, anchor).mean(axis=0)
    return AxisEstimate(direction, point, tuple(a.marker_id for a in axes), "mean")


def combine_axes_kmeans(
    axes: Sequence[MarkerAxis],
    *,
    n_clusters: int = 2,
    seed: int = 0,
    length_scale_mm: float | None = None,
) -> AxisEstimate:
    """The paper's combination: K-means over the marker axes, the largest cluster's mean axis.

    Each axis is a feature vector [L * direction, point], where the point is the axis
    line's point closest to the mean circle centre (so markers at different heights
    along the same line agree) and L (default: the mean circle radius) turns a tilt
    into the displacement it causes at the blade, so that both parts weigh alike.
    Ties between equally large clusters go to the tighter one. ``n_clusters`` is
    capped at the number of axes.
    """
    if not axes:
        raise FitError("too_few_points", "no marker axis to combine")
    scale = float(np.mean([a.radius_mm for a in axes])) if length_scale_mm is None else float(length_scale_mm)
    anchor = np.mean([a.point_mm for a in axes], axis=0)
    pts = _line_points(axes, anchor)
    dirs = np.array([a.direction for a in axes])
    feats = np.hstack([scale * dirs, pts])
    k = min(int(n_clusters), len(axes))
    labels, centres, _ = kmeans(feats, k, seed=seed)
    counts = np.bincount(labels, minlength=k)
    spread = np.array([np.sum((feats[labels == c] - centres[c]) ** 2) / max(counts[c], 1) for c in range(k)])
    order = sorted(range(k), key=lambda c: (-int(counts[c]), float(spread[c])))
    chosen = [a for a, lab in zip(axes, labels, strict=True) if lab == order[0]]
    est = mean_axis(chosen)
    return AxisEstimate(est.direction, est.point_mm, est.marker_ids, "kmeans")


def marker_residuals(
    points: PointTable, direction: ArrayLike, point_mm: ArrayLike
) -> dict[int, tuple[float, float, float]]:
    """Per marker, against a given axis: (height mm, radius mm, RMS 3D distance mm from its circle).

    Height and radius are each marker's mean axial coordinate (from ``point_mm``) and mean
    distance from the axis, i.e. the best circle about this axis.
    """
    n = unit(direction)
    c = np.asarray(point_mm, dtype=np.float64)
    out: dict[int, tuple[float, float, float]] = {}
    d = points.xyz_mm - c
    a = d @ n
    rad = np.sqrt(np.maximum(np.sum(d**2, axis=1) - a**2, 0.0))
    for mid in points.marker_ids():
        sel = points.marker_id == mid
        h = float(a[sel].mean())
        r = float(rad[sel].mean())
        rms = float(np.sqrt(np.mean((a[sel] - h) ** 2 + (rad[sel] - r) ** 2)))
        out[mid] = (h, r, rms)
    return out


def _mad_sigma(r: NDArray[np.float64]) -> float:
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


class _JointProblem:
    """Residuals and Jacobian of the joint axis fit, in a basis fixed at the initial axis."""

    def __init__(self, xyz: NDArray[np.float64], idx: NDArray[np.int64], n_markers: int, init: AxisEstimate):
        self.xyz = xyz
        self.idx = idx
        self.m = n_markers
        self.n0 = unit(init.direction)
        self.e1, self.e2 = plane_basis(self.n0)
        self.c0 = np.asarray(init.point_mm, dtype=np.float64)
        self.sa = np.ones(xyz.shape[0])
        self.sr = np.ones(xyz.shape[0])

    def axis(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        mvec = self.n0 + x[0] * self.e1 + x[1] * self.e2
        ell = float(np.linalg.norm(mvec))
        return mvec / ell, self.c0 + x[2] * self.e1 + x[3] * self.e2, ell

    def raw(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Axial and radial residuals in mm, (K,) each."""
        n, c, _ = self.axis(x)
        d = self.xyz - c
        a = d @ n
        rad = np.sqrt(np.maximum(np.sum(d**2, axis=1) - a**2, 1e-300))
        h = x[4 : 4 + self.m][self.idx]
        rho = x[4 + self.m :][self.idx]
        return a - h, rad - rho

    def fun(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        ra, rr = self.raw(x)
        return np.concatenate([ra / self.sa, rr / self.sr])

    def jac(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        n, c, ell = self.axis(x)
        d = self.xyz - c
        a = d @ n
        rad = np.sqrt(np.maximum(np.sum(d**2, axis=1) - a**2, 1e-300))
        k = self.xyz.shape[0]
        jac = np.zeros((2 * k, 4 + 2 * self.m))
        rows = np.arange(k)
        for col, e in ((0, self.e1), (1, self.e2)):
            dn = (e - n * float(n @ e)) / ell
            da = d @ dn
            jac[:k, col] = da
            jac[k:, col] = -a * da / rad
        for col, e in ((2, self.e1), (3, self.e2)):
            dac = -float(e @ n)
            jac[:k, col] = dac
            jac[k:, col] = (-(d @ e) - a * dac) / rad
        jac[rows, 4 + self.idx] = -1.0
        jac[k + rows, 4 + self.m + self.idx] = -1.0
        jac[:k] /= self.sa[:, None]
        jac[k:] /= self.sr[:, None]
        return jac


def _solve_joint(
    points: PointTable, init: AxisEstimate, *, loss: str, f_scale: float, passes: int
) -> tuple[AxisEstimate, dict[int, tuple[float, float, float]], float, float, int]:
    ids = points.marker_ids()
    lookup = {m: i for i, m in enumerate(ids)}
    idx = np.array([lookup[int(m)] for m in points.marker_id], dtype=np.int64)
    prob = _JointProblem(points.xyz_mm, idx, len(ids), init)
    start = marker_residuals(points, init.direction, init.point_mm)
    x = np.concatenate([np.zeros(4), [start[m][0] for m in ids], [start[m][1] for m in ids]])
    nfev = 0
    sig_a = sig_r = 1.0
    for _ in range(max(1, passes)):
        n_cur, _, _ = prob.axis(x)
        if points.cov_mm2 is not None:
            d = points.xyz_mm - prob.axis(x)[1]
            radial = d - np.outer(d @ n_cur, n_cur)
            u = radial / np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-300)
            prob.sa = np.sqrt(np.maximum(np.einsum("i,kij,j->k", n_cur, points.cov_mm2, n_cur), 1e-12))
            prob.sr = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", u, points.cov_mm2, u), 1e-12))
        else:
            ra, rr = prob.raw(x)
            sig_a = max(_mad_sigma(ra), 1e-9)
            sig_r = max(_mad_sigma(rr), 1e-9)
            prob.sa = np.full(len(points), sig_a)
            prob.sr = np.full(len(points), sig_r)
        res = least_squares(
            prob.fun, x, jac=prob.jac, loss=loss, f_scale=f_scale, method="trf", x_scale="jac",
            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
        )  # fmt: skip
        nfev += int(res.nfev)
        if not np.all(np.isfinite(res.x)):
            raise FitError("no_convergence", "the joint axis fit diverged")
        x = res.x
    n_fit, c_fit, _ = prob.axis(x)
    if points.cov_mm2 is not None:
        sig_a, sig_r = float(np.median(prob.sa)), float(np.median(prob.sr))
    per = marker_residuals(points, n_fit, c_fit)
    return AxisEstimate(unit(n_fit), c_fit, tuple(ids), "joint"), per, sig_a, sig_r, nfev


def fit_axis_joint(
    points: PointTable,
    *,
    init: AxisEstimate,
    loss: str = "soft_l1",
    f_scale: float = 3.0,
    reject_factor: float = 3.0,
    reject_floor_mm: float = 0.5,
    max_reject_fraction: float = 0.5,
    min_points_per_marker: int = 4,
    passes: int = 2,
) -> JointAxisFit:
    """ONE axis fitted to all markers' positions at once, robustly.

    points: the reference session's points, (K, 3) mm in any one frame (normally the rig
    frame), with covariances if known. Parameters: the axis direction (2), a point on it
    (2), and per marker its height along the axis and its radius. Residuals per point:
    the axial offset from the marker's height and the radial offset from its radius,
    each divided by its standard deviation (from the covariances, or, without them,
    from a robust (MAD) estimate per residual kind, refreshed each of ``passes``
    passes); ``loss``/``f_scale`` (in those units) are scipy's robust loss. The solution
    keeps the initial axis's sign.

    After a fit, markers whose RMS distance from their circle exceeds ``reject_factor``
    times the markers' lower quartile and that quartile plus ``reject_floor_mm`` are
    rejected and the fit is redone without them, until none stands out. Raises FitError ``too_few_points`` when
    no marker has ``min_points_per_marker`` positions, ``too_many_rejected`` when more
    than ``max_reject_fraction`` of the markers would go.
    """
    rejected: list[tuple[int, str]] = []
    keep: list[int] = []
    for mid in points.marker_ids():
        count = int(np.sum(points.marker_id == mid))
        if count < min_points_per_marker:
            rejected.append((mid, f"{count} positions, fewer than {min_points_per_marker}"))
        else:
            keep.append(mid)
    if not keep:
        raise FitError("too_few_points", "no marker has enough positions for the joint axis fit")
    n_start = len(keep)
    n_outliers = 0
    current = init
    while True:
        sub = points.select(np.isin(points.marker_id, keep))
        axis, per, sig_a, sig_r, nfev = _solve_joint(sub, current, loss=loss, f_scale=f_scale, passes=passes)
        rms = np.array([per[m][2] for m in keep])
        # The yardstick is the lower quartile, not the median, so that even a majority of
        # bad markers stands out against the good quarter (and then fails the fit below).
        ref = float(np.quantile(rms, 0.25))
        bad = [
            m for m, e in zip(keep, rms, strict=True) if e > reject_factor * ref and e > ref + reject_floor_mm
        ]
        if not bad:
            break
        if n_outliers + len(bad) > max_reject_fraction * n_start:
            raise FitError(
                "too_many_rejected",
                f"markers {bad} stand out of the joint axis fit on top of {n_outliers} already "
                f"rejected: more than {max_reject_fraction:.0%} of the markers disagree with one axis",
            )
        for m in bad:
            rejected.append((m, f"RMS {per[m][2]:.3f} mm from its circle, lower quartile {ref:.3f} mm"))
        n_outliers += len(bad)
        keep = [m for m in keep if m not in bad]
        current = axis
    if float(axis.direction @ init.direction) < 0.0:
        axis = AxisEstimate(-axis.direction, axis.point_mm, axis.marker_ids, axis.method)
    return JointAxisFit(
        axis=axis,
        marker_ids=tuple(keep),
        heights_mm=tuple(float(per[m][0]) for m in keep),
        radii_mm=tuple(float(per[m][1]) for m in keep),
        rms_mm=tuple(float(per[m][2]) for m in keep),
        rejected=tuple(rejected),
        sigma_axial_mm=float(sig_a),
        sigma_radial_mm=float(sig_r),
        nfev=nfev,
    )


def joint_axis_sensitivity(
    points: PointTable, axis: AxisEstimate, moves: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(3, Q): how the joint fit's axis direction turns when the points move by ``moves``.

    points: the points the fit used (rig frame), ``axis`` its solution; moves (K, 3, Q): Q
    displacement fields of the points (mm). First order at the solution, by implicit
    differentiation of its normal equations: the residuals' change dr = (dr/dX) dX is
    fitted by the Gauss-Newton step -(J'J)^-1 J' dr in the same parameters (direction,
    point, per-marker height and radius) and scaling as :func:`fit_axis_joint`'s last
    pass (its robust loss is quadratic for the small residuals of an accepted fit).
    """
    ids = points.marker_ids()
    lookup = {m: i for i, m in enumerate(ids)}
    idx = np.array([lookup[int(m)] for m in points.marker_id], dtype=np.int64)
    prob = _JointProblem(points.xyz_mm, idx, len(ids), axis)
    start = marker_residuals(points, axis.direction, axis.point_mm)
    x = np.concatenate([np.zeros(4), [start[m][0] for m in ids], [start[m][1] for m in ids]])
    n, c, _ = prob.axis(x)
    d = points.xyz_mm - c
    a = d @ n
    radial = d - np.outer(a, n)
    u = radial / np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-300)
    if points.cov_mm2 is not None:
        prob.sa = np.sqrt(np.maximum(np.einsum("i,kij,j->k", n, points.cov_mm2, n), 1e-12))
        prob.sr = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", u, points.cov_mm2, u), 1e-12))
    else:
        ra, rr = prob.raw(x)
        prob.sa = np.full(len(points), max(_mad_sigma(ra), 1e-9))
        prob.sr = np.full(len(points), max(_mad_sigma(rr), 1e-9))
    jac = prob.jac(x)
    mv = np.asarray(moves, dtype=np.float64)
    dr = np.concatenate(
        [np.einsum("i,kiq->kq", n, mv) / prob.sa[:, None], np.einsum("ki,kiq->kq", u, mv) / prob.sr[:, None]]
    )
    dx = -np.linalg.lstsq(jac, dr, rcond=None)[0]
    return np.asarray(np.outer(prob.e1, dx[0]) + np.outer(prob.e2, dx[1]), dtype=np.float64)


__all__ = [
    "AxisEstimate",
    "JointAxisFit",
    "combine_axes_kmeans",
    "fit_axis_joint",
    "joint_axis_sensitivity",
    "kmeans",
    "marker_residuals",
    "mean_axis",
]
