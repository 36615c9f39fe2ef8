"""Stereo bundle adjustment: both cameras, the rig and every target pose refined together.

The unknowns are each camera's intrinsics (fx, fy, cx, cy px; skew fixed at 0) and the
free coefficients of the chosen distortion model (OpenCV's, formats.md order), the rig's
relative pose (the Rodrigues vector ``rvec`` rad of R and T in the target's unit, mm,
with X_right = R X_left + T) and one pose of the target per view. A stereo pair's two
images share one pose, given in the left camera's frame (the right image is projected
through R, T); an image that only one camera could use has its own pose in that camera's
frame and constrains only that camera's intrinsics.

The residuals are projected minus detected positions, px, two per corner and image,
through ``cv2.projectPoints``. The Jacobians are analytic: ``cv2.projectPoints`` gives
the derivatives with respect to (rvec, tvec, f, c, dist), ``cv2.composeRT`` chains them
through the rig's pose for the right image of a pair. Levenberg-Marquardt (Marquardt's
diagonal scaling, Nielsen's damping update) solves the normal equations with each
view's 6 x 6 pose block eliminated by the Schur complement, so an iteration costs one
small dense solve in the rig's parameters plus a few 6 x 6 solves per view.

Outliers: after each solve every corner's residual is compared with the robust
residual scale of its camera, sigma = 1.4826 x the median absolute residual coordinate
(the MAD). A corner whose residual is more than ``corner_sigma`` (5) sigmas is dropped
and the problem solved again, until none stands out; an image in which more than
``max_bad_fraction`` (20 %) of the corners stand out is not a few bad corners but a bad
view, and its whole view is dropped. Every fit, the last one included, is plain least
squares: nothing good is down-weighted.

Uncertainty: at the solution, the rig parameters' covariance is sigma^2 S^-1, S the
Schur complement of the pose blocks in J'J (the Gauss-Newton normal matrix), i.e. the
poses marginalised, and sigma^2 = SSR / (n_obs - n_params) the residual variance per
coordinate. It is the covariance of a least-squares estimate whose corner errors are
independent with equal variance; correlated detection errors make it optimistic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.vision.calibration_camera import (
    CORNER_SIGMA,
    MAX_BAD_FRACTION,
    DistortionModel,
    screen_corners,
)
from flapscope.vision.calibration_report import DroppedCorner

F64 = NDArray[np.float64]

STAGE = "stereo bundle adjustment"
_MAX_ROUNDS = 50  # of corner screening: each drops the worst corners of every view

_FULL_DIST = {"k1k2": 5, "k1k2p1p2": 5, "k1k2p1p2k3": 5, "rational": 8}
_FREE_DIST: dict[str, tuple[int, ...]] = {
    "k1k2": (0, 1),
    "k1k2p1p2": (0, 1, 2, 3),
    "k1k2p1p2k3": (0, 1, 2, 3, 4),
    "rational": (0, 1, 2, 3, 4, 5, 6, 7),
}
_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
_SIDES = ("left", "right")


def distortion_length(distortion: DistortionModel) -> int:
    """How many OpenCV coefficients a model's dist vector holds (5, or 8 for rational)."""
    return _FULL_DIST[distortion]


def rig_parameter_names(distortion: DistortionModel, *, refine_intrinsics: bool = True) -> tuple[str, ...]:
    """Names of the rig parameters, in the order of the covariance (docs/calibration.md).

    ``left.fx``, ``left.fy``, ``left.cx``, ``left.cy`` (px) and the model's free
    distortion coefficients ``left.k1``, ``left.k2`` [, ``left.p1``, ``left.p2``
    [, ``left.k3`` [, ``left.k4``, ``left.k5``, ``left.k6``]]] (unitless), the same for
    ``right.``, then ``rvec_rad.x/y/z`` (the Rodrigues vector of R, rad) and ``T.x/y/z``
    (the target's unit, mm). With the intrinsics fixed only the last six.
    """
    names: list[str] = []
    if refine_intrinsics:
        for side in _SIDES:
            names += [f"{side}.{n}" for n in ("fx", "fy", "cx", "cy")]
            names += [f"{side}.{_DIST_NAMES[i]}" for i in _FREE_DIST[distortion]]
    names += ["rvec_rad.x", "rvec_rad.y", "rvec_rad.z", "T.x", "T.y", "T.z"]
    return tuple(names)


@dataclass(frozen=True)
class BundleImage:
    """One image of the target in the adjustment.

    ``camera`` 0 (left) or 1 (right); ``view`` the index of its target pose; ``stereo``:
    the pose is in the left camera's frame and this right image is projected through
    (R, T). ``object_points`` (K, 3) mm target frame, ``image_points`` (K, 2) px (x, y);
    ``labels`` (K,) the index of each point in the detection as the caller names it.
    """

    name: str
    camera: int
    view: int
    stereo: bool
    object_points: F64
    image_points: F64
    labels: NDArray[np.intp]


@dataclass(frozen=True)
class BundleStart:
    """Starting values: K (3, 3) and full-length dist of each camera, the rig's rvec (3,)
    rad and T (3,), and the target poses (V, 6): rvec rad, tvec mm."""

    K: tuple[F64, F64]
    dist: tuple[F64, F64]
    rvec: F64
    T: F64
    poses: F64


@dataclass(frozen=True)
class BundleResult:
    """The adjusted rig and what the adjustment saw.

    ``covariance`` (P, P) of ``parameters`` (rig_parameter_names order; rad for rvec);
    ``sigma_px`` the residual scale per coordinate (sqrt of SSR / (n_obs - n_params));
    ``rms_px`` the RMS of the 2-D residual over the corners used; ``residuals`` (K, 2) px
    of every image and ``active`` (K,) which corners were used; ``dropped_views`` maps a
    view index to the reason its view was dropped.
    """

    K: tuple[F64, F64]
    dist: tuple[F64, F64]
    R: F64
    T: F64
    poses: F64
    parameters: tuple[str, ...]
    covariance: F64
    sigma_px: float
    rms_px: float
    residuals: tuple[F64, ...]
    active: tuple[NDArray[np.bool_], ...]
    dropped_corners: tuple[DroppedCorner, ...]
    dropped_views: dict[int, str]
    iterations: int
    observations: int

    @property
    def std(self) -> dict[str, float]:
        """Each rig parameter's standard deviation (px, unitless, rad, mm)."""
        d = np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        return {n: float(s) for n, s in zip(self.parameters, d, strict=True)}


class _Layout:
    """Where each unknown sits: the rig block (cameras, rvec, T) then 6 per view."""

    def __init__(self, distortion: DistortionModel, refine_intrinsics: bool, views: int) -> None:
        self.nd = _FULL_DIST[distortion]
        self.cam = 4 + self.nd  # fx fy cx cy dist...
        self.full = 2 * self.cam + 6
        free: list[int] = []
        if refine_intrinsics:
            for c in range(2):
                free += [c * self.cam + i for i in range(4)]
                free += [c * self.cam + 4 + i for i in _FREE_DIST[distortion]]
        free += list(range(2 * self.cam, self.full))
        self.free = np.array(free, dtype=np.intp)
        self.views = views

    def unpack(self, g: F64) -> tuple[list[F64], list[F64], F64, F64]:
        Ks, ds = [], []
        for c in range(2):
            b = g[c * self.cam : (c + 1) * self.cam]
            Ks.append(np.array([[b[0], 0.0, b[2]], [0.0, b[1], b[3]], [0.0, 0.0, 1.0]]))
            ds.append(b[4:].copy())
        s = 2 * self.cam
        return Ks, ds, g[s : s + 3].copy(), g[s + 3 : s + 6].copy()

    def pack(self, start: BundleStart) -> F64:
        parts: list[F64] = []
        for K, d in zip(start.K, start.dist, strict=True):
            dd = np.zeros(self.nd)
            d = np.asarray(d, dtype=np.float64).ravel()
            dd[: min(len(d), self.nd)] = d[: self.nd]
            parts.append(np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]]))
            parts.append(dd)
        parts += [np.asarray(start.rvec, np.float64).ravel(), np.asarray(start.T, np.float64).ravel()]
        return np.concatenate(parts)


def _project(
    image: BundleImage, g: F64, pose: F64, layout: _Layout, *, jacobian: bool
) -> tuple[F64, F64 | None, F64 | None]:
    """Residuals (2K,) px of all K points of ``image``, and their Jacobians with respect to
    the full rig block (2K, layout.full) and the view's pose (2K, 6)."""
    Ks, ds, rs, ts = layout.unpack(g)
    c = image.camera
    rv, tv = pose[:3], pose[3:]
    if image.stereo:
        composed = cv2.composeRT(rv, tv, rs, ts)
        r3, t3 = np.asarray(composed[0]).ravel(), np.asarray(composed[1]).ravel()
    else:
        r3, t3 = rv, tv
    proj, jac = cv2.projectPoints(image.object_points, r3, t3, Ks[c], ds[c])
    res = (np.asarray(proj, np.float64).reshape(-1, 2) - image.image_points).ravel()
    if not jacobian:
        return res, None, None
    jac = np.asarray(jac, dtype=np.float64)
    j_r, j_t = jac[:, 0:3], jac[:, 3:6]
    jg = np.zeros((res.size, layout.full))
    o = c * layout.cam
    jg[:, o : o + 4] = jac[:, 6:10]
    jg[:, o + 4 : o + 4 + layout.nd] = jac[:, 10 : 10 + layout.nd]
    if image.stereo:
        _, _, dr3dr1, _, dr3dr2, _, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = (np.asarray(m) for m in composed)
        jv = np.hstack([j_r @ dr3dr1 + j_t @ dt3dr1, j_t @ dt3dt1])
        s = 2 * layout.cam
        jg[:, s : s + 3] = j_r @ dr3dr2 + j_t @ dt3dr2
        jg[:, s + 3 : s + 6] = j_t @ dt3dt2
    else:
        jv = np.hstack([j_r, j_t])
    return res, jg, jv


@dataclass
class _Normal:
    cost: float
    U: F64  # (G, G)
    W: F64  # (V, G, 6)
    V: F64  # (V, 6, 6)
    bg: F64  # (G,)
    bv: F64  # (V, 6)


def _normal_equations(
    images: Sequence[BundleImage], active: Sequence[NDArray[np.bool_]], g: F64, poses: F64, layout: _Layout
) -> _Normal:
    G = layout.free.size
    nv = layout.views
    out = _Normal(
        0.0, np.zeros((G, G)), np.zeros((nv, G, 6)), np.zeros((nv, 6, 6)), np.zeros(G), np.zeros((nv, 6))
    )
    for im, act in zip(images, active, strict=True):
        if not act.any():
            continue
        res, jg_full, jv = _project(im, g, poses[im.view], layout, jacobian=True)
        assert jg_full is not None and jv is not None
        rows = np.repeat(act, 2)
        r = res[rows]
        jg = jg_full[rows][:, layout.free]
        jvv = jv[rows]
        out.cost += float(r @ r)
        out.U += jg.T @ jg
        out.W[im.view] += jg.T @ jvv
        out.V[im.view] += jvv.T @ jvv
        out.bg += jg.T @ r
        out.bv[im.view] += jvv.T @ r
    return out


def _cost(
    images: Sequence[BundleImage], active: Sequence[NDArray[np.bool_]], g: F64, poses: F64, layout: _Layout
) -> float:
    total = 0.0
    for im, act in zip(images, active, strict=True):
        if act.any():
            res, _, _ = _project(im, g, poses[im.view], layout, jacobian=False)
            r = res[np.repeat(act, 2)]
            total += float(r @ r)
    return total


def _schur(ne: _Normal, mu: float, used: NDArray[np.bool_]) -> tuple[F64, F64, F64]:
    """The damped Schur complement S (G, G), its right-hand side (G,) and the inverse pose
    blocks (V, 6, 6); unused views get identity blocks and no say."""
    dU = np.diag(np.maximum(np.diag(ne.U), 1e-12))
    V = ne.V.copy()
    diag = np.maximum(np.einsum("vii->vi", V), 1e-12)
    V += mu * np.einsum("vi,ij->vij", diag, np.eye(6))
    V[~used] = np.eye(6)
    Vinv = np.linalg.inv(V)
    Vinv[~used] = 0.0
    WVi = np.einsum("vgi,vij->vgj", ne.W, Vinv)
    S = ne.U + mu * dU - np.einsum("vgi,vhi->gh", WVi, ne.W)
    rhs = -ne.bg + np.einsum("vgi,vi->g", WVi, ne.bv)
    return np.asarray(S, np.float64), np.asarray(rhs, np.float64), np.asarray(Vinv, np.float64)


def _solve(
    images: Sequence[BundleImage],
    active: Sequence[NDArray[np.bool_]],
    g: F64,
    poses: F64,
    layout: _Layout,
    used: NDArray[np.bool_],
    max_iterations: int,
) -> tuple[F64, F64, int]:
    """Levenberg-Marquardt from (g, poses); the adjusted (g, poses) and the iterations taken."""
    g, poses = g.copy(), poses.copy()
    mu, nu = 1e-3, 2.0
    ne = _normal_equations(images, active, g, poses, layout)
    it = 0
    while it < max_iterations:
        it += 1
        S, rhs, Vinv = _schur(ne, mu, used)
        try:
            dg = np.linalg.solve(S, rhs)
        except np.linalg.LinAlgError:
            mu *= nu
            nu *= 2.0
            continue
        dv = -np.einsum("vij,vj->vi", Vinv, ne.bv + np.einsum("vgi,g->vi", ne.W, dg))
        g_new = g.copy()
        g_new[layout.free] += dg
        poses_new = poses + dv
        # The reduction the linear model predicts, -2 b'dx - dx'J'J dx: when it is below
        # 1e-10 of the cost (parameters moving by ~1e-5 of their sigma) there is nothing left.
        jtj_dg = ne.U @ dg + np.einsum("vgi,vi->g", ne.W, dv)
        jtj_dv = np.einsum("vgi,g->vi", ne.W, dg) + np.einsum("vij,vj->vi", ne.V, dv)
        predicted = -2.0 * (ne.bg @ dg + np.sum(ne.bv * dv)) - (dg @ jtj_dg + np.sum(dv * jtj_dv))
        if predicted <= 1e-10 * ne.cost:
            break
        cost_new = _cost(images, active, g_new, poses_new, layout)
        if cost_new < ne.cost:
            rho = (ne.cost - cost_new) / predicted
            gained, previous = ne.cost - cost_new, ne.cost
            g, poses = g_new, poses_new
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            ne = _normal_equations(images, active, g, poses, layout)
            if gained <= 1e-10 * previous:
                break
        else:
            mu *= nu
            nu *= 2.0
            if mu > 1e12:
                break
    return g, poses, it


def _residuals(images: Sequence[BundleImage], g: F64, poses: F64, layout: _Layout) -> list[F64]:
    return [_project(im, g, poses[im.view], layout, jacobian=False)[0].reshape(-1, 2) for im in images]


def _used_views(
    images: Sequence[BundleImage], active: Sequence[NDArray[np.bool_]], views: int
) -> NDArray[np.bool_]:
    used = np.zeros(views, dtype=bool)
    for im, a in zip(images, active, strict=True):
        if a.any():
            used[im.view] = True
    return used


def bundle_adjust(
    images: Sequence[BundleImage],
    start: BundleStart,
    *,
    distortion: DistortionModel = "k1k2p1p2k3",
    refine_intrinsics: bool = True,
    active: Sequence[NDArray[np.bool_]] | None = None,
    corner_sigma: float | None = CORNER_SIGMA,
    max_bad_fraction: float = MAX_BAD_FRACTION,
    max_iterations: int = 100,
) -> BundleResult:
    """The stereo bundle adjustment of ``images`` from ``start`` (see the module docstring).

    ``active`` (one (K,) bool per image; default all) says which corners may be used.
    ``corner_sigma`` None keeps every corner. Raises ValueError when no image is usable or
    the views leave a rig parameter undetermined (a singular normal matrix).
    """
    nv = int(start.poses.shape[0])
    layout = _Layout(distortion, refine_intrinsics, nv)
    g = layout.pack(start)
    poses = np.asarray(start.poses, dtype=np.float64).copy()
    if active is None:
        act = [np.ones(len(im.image_points), dtype=bool) for im in images]
    else:
        act = [np.asarray(a, dtype=bool).copy() for a in active]
    if not refine_intrinsics:
        # An image seen by one camera only says nothing about the rig when the cameras are fixed.
        pair_views = {im.view for im in images if im.stereo}
        act = [a & (im.view in pair_views) for im, a in zip(images, act, strict=True)]
    dropped_corners: list[DroppedCorner] = []
    dropped_views: dict[int, str] = {}
    iterations = 0
    for screening in range(_MAX_ROUNDS + 1):
        used = _used_views(images, act, nv)
        if not used.any():
            raise ValueError("no image of the target is left to adjust")
        g, poses, it = _solve(images, act, g, poses, layout, used, max_iterations)
        iterations += it
        if corner_sigma is None or screening == _MAX_ROUNDS:
            break
        res = _residuals(images, g, poses, layout)
        changed = False
        for c in range(2):
            idx = [i for i, im in enumerate(images) if im.camera == c and act[i].any()]
            sigma, drop, bad_views = screen_corners(
                [res[i] for i in idx], [act[i] for i in idx], corner_sigma, max_bad_fraction
            )
            for j in bad_views:
                im, r, a = images[idx[j]], res[idx[j]], act[idx[j]]
                norm = np.hypot(r[:, 0], r[:, 1]) / sigma
                dropped_views.setdefault(
                    im.view,
                    f"{_SIDES[c]} image: more than {max_bad_fraction:.0%} of its {len(a)} corners stand "
                    f"out in the stereo bundle adjustment ({int((~a).sum())} left out already, and "
                    f"{int((a & (norm > corner_sigma)).sum())} more over {corner_sigma:g} x the "
                    f"robust sigma {sigma:.3f} px, worst {float(norm[a].max() * sigma):.2f} px): "
                    "blur, a moving or bent target, or wrong corners",
                )
            for j, bad in zip(idx, drop, strict=True):
                im, r = images[j], res[j]
                for k in np.flatnonzero(bad):
                    e = float(np.hypot(*r[k]))
                    dropped_corners.append(
                        DroppedCorner(im.name, _SIDES[c], int(im.labels[k]), e, e / sigma, STAGE)
                    )
                act[j] &= ~bad
                changed |= bool(bad.any())
        for i, im in enumerate(images):
            if im.view in dropped_views and act[i].any():
                act[i][:] = False
                changed = True
        if not changed:
            break
    used = _used_views(images, act, nv)
    ne = _normal_equations(images, act, g, poses, layout)
    S, _, _ = _schur(ne, 0.0, used)
    n_obs = 2 * sum(int(a.sum()) for a in act)
    n_par = layout.free.size + 6 * int(used.sum())
    if n_obs <= n_par:
        raise ValueError(f"{n_obs} residuals cannot determine {n_par} unknowns")
    sigma2 = ne.cost / (n_obs - n_par)
    # Judge the rank on the correlation scale, so that the parameters' units do not matter.
    scale = 1.0 / np.sqrt(np.maximum(np.diag(S), 1e-300))
    if np.linalg.eigvalsh(S * np.outer(scale, scale)).min() < 1e-12:
        raise ValueError(
            "the views do not determine every rig parameter (the normal matrix is singular): "
            "take views with the target tilted in different directions"
        )
    cov = sigma2 * np.linalg.inv(S)
    cov = 0.5 * (cov + cov.T)
    Ks, ds, rs, ts = layout.unpack(g)
    res = _residuals(images, g, poses, layout)
    n_corners = sum(int(a.sum()) for a in act)
    rms = float(np.sqrt(ne.cost / max(n_corners, 1)))
    return BundleResult(
        K=(Ks[0], Ks[1]),
        dist=(ds[0], ds[1]),
        R=np.asarray(cv2.Rodrigues(rs)[0], dtype=np.float64),
        T=ts,
        poses=poses,
        parameters=rig_parameter_names(distortion, refine_intrinsics=refine_intrinsics),
        covariance=cov,
        sigma_px=float(np.sqrt(sigma2)),
        rms_px=rms,
        residuals=tuple(res),
        active=tuple(act),
        dropped_corners=tuple(dropped_corners),
        dropped_views=dropped_views,
        iterations=iterations,
        observations=n_obs,
    )
