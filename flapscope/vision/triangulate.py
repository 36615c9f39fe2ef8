"""3D points from matched marker centres, with reprojection residuals and covariances.

Two ways, both giving points in the rig frame (the left camera's frame, mm):

- :func:`triangulate_q`, the paper's: ``W [x y z 1]' = Q [u_l v_l d 1]'`` with
  ``d = u_l - u_r`` in rectified pixels, then rotated back from the rectified frame
  (X_rig = R1' X_rect). It uses v_l only; the right view's row is ignored.
- :func:`triangulate_points`: centres undistorted (``cv2.undistortPoints``), a linear
  (DLT) solution, then a few Gauss-Newton steps minimising the reprojection error in the
  ideal (undistorted) pixel planes of both cameras, weighted by the centres' sigmas.

Each point's covariance (3, 3) mm^2 is J' W J inverted (Gauss-Newton) or J S J'
(the Q formula), from the centres' standard errors sigma_px; the reprojection residual
is measured through the full camera model, in distorted pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Triangulated:
    """xyz (N, 3) mm rig frame; residual_px (N,) RMS of the 4 reprojection components; cov_mm2 (N, 3, 3)."""

    xyz: FloatArray
    residual_px: FloatArray
    cov_mm2: FloatArray


def _sigma2(sigma_px: FloatArray | float | None, n: int) -> FloatArray:
    """(N, 2) standard errors (left, right) px from a scalar, (N,) or (N, 2)."""
    if sigma_px is None:
        return np.full((n, 2), 0.02)
    s = np.asarray(sigma_px, dtype=np.float64)
    if s.ndim == 0:
        return np.full((n, 2), float(s))
    if s.ndim == 1:
        return np.stack([s, s], axis=1)
    return s.reshape(n, 2)


def reprojection_residuals(
    xyz: FloatArray, uv_left: FloatArray, uv_right: FloatArray, calibration: Calibration
) -> FloatArray:
    """(N,) px: RMS over the four coordinates of (projected - measured), through the full model."""
    pts = np.asarray(xyz, dtype=np.float64).reshape(-1, 1, 3)
    if pts.shape[0] == 0:
        return np.zeros(0)
    zero = np.zeros(3)
    pl, _ = cv2.projectPoints(pts, zero, zero, calibration.left.K_array, calibration.left.dist_array)
    rvec, _ = cv2.Rodrigues(calibration.R_array)
    pr, _ = cv2.projectPoints(
        pts, rvec, calibration.T_array, calibration.right.K_array, calibration.right.dist_array
    )
    el = pl.reshape(-1, 2) - uv_left
    er = pr.reshape(-1, 2) - uv_right
    return np.asarray(np.sqrt(((el**2).sum(axis=1) + (er**2).sum(axis=1)) / 4.0), dtype=np.float64)


def triangulate_q(
    rect_left: FloatArray,
    rect_right: FloatArray,
    Q: FloatArray,
    R1: FloatArray,
    *,
    sigma_px: FloatArray | float | None = None,
    axis: int = 0,
) -> tuple[FloatArray, FloatArray]:
    """Points (N, 3) mm rig frame and covariances (N, 3, 3) by the reprojection matrix Q.

    ``rect_left``, ``rect_right`` (N, 2) rectified px; sigmas are taken as the same in
    rectified pixels (rectification rotates and barely scales the image near the markers).
    ``axis``: the rectified axis the baseline runs along (0: x; 1: y, a vertical rig, whose
    Q from ``cv2.stereoRectify`` takes the disparity of rows), as in
    :attr:`flapscope.vision.stereo.Rectification.axis`.
    """
    ul = np.asarray(rect_left, dtype=np.float64).reshape(-1, 2)
    ur = np.asarray(rect_right, dtype=np.float64).reshape(-1, 2)
    n = ul.shape[0]
    d = ul[:, axis] - ur[:, axis]
    vec = np.stack([ul[:, 0], ul[:, 1], d, np.ones(n)], axis=1)
    h = vec @ Q.T
    w = h[:, 3]
    if np.any(np.abs(w) < 1e-12):
        raise ValueError("a pair with zero disparity cannot be triangulated")
    x_rect = h[:, :3] / w[:, None]
    # dX/d(u, v, d) = (Q[:3, :3] - X q3') / w, q3 the last row of Q over (u, v, d).
    jac_uvd = (Q[None, :3, :3] - x_rect[:, :, None] * Q[None, 3, :3][:, None, :]) / w[:, None, None]
    # (u_l, v_l, c_r) -> (u, v, d), c_r the right point's coordinate along ``axis``: d = c_l - c_r.
    ju = jac_uvd[:, :, 0] + (jac_uvd[:, :, 2] if axis == 0 else 0.0)
    jv = jac_uvd[:, :, 1] + (jac_uvd[:, :, 2] if axis == 1 else 0.0)
    jac = np.stack([ju, jv, -jac_uvd[:, :, 2]], axis=2)
    s = _sigma2(sigma_px, n)
    var = np.stack([s[:, 0] ** 2, s[:, 0] ** 2, s[:, 1] ** 2], axis=1)
    cov_rect = np.einsum("nik,nk,njk->nij", jac, var, jac)
    xyz = x_rect @ R1  # R1' X_rect, row-wise
    cov = np.einsum("ki,nkl,lj->nij", R1, cov_rect, R1)
    return np.asarray(xyz, dtype=np.float64), np.asarray(cov, dtype=np.float64)


def triangulate_points(
    uv_left: FloatArray,
    uv_right: FloatArray,
    calibration: Calibration,
    *,
    sigma_px: FloatArray | float | None = None,
    iterations: int = 2,
) -> Triangulated:
    """Points from distorted centres (N, 2) px of both views; see the module docstring."""
    ul = np.asarray(uv_left, dtype=np.float64).reshape(-1, 2)
    ur = np.asarray(uv_right, dtype=np.float64).reshape(-1, 2)
    n = ul.shape[0]
    if n == 0:
        return Triangulated(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3, 3)))
    k1, k2 = calibration.left.K_array, calibration.right.K_array
    nl = _undistort(ul, k1, calibration.left.dist_array)
    nr = _undistort(ur, k2, calibration.right.dist_array)
    r, t = calibration.R_array, calibration.T_array
    # Linear solution in normalised coordinates: rows x P3 - P1, y P3 - P2 of both cameras.
    p_l = np.hstack([np.eye(3), np.zeros((3, 1))])
    p_r = np.hstack([r, t[:, None]])
    a = np.stack(
        [
            nl[:, 0, None] * p_l[2] - p_l[0],
            nl[:, 1, None] * p_l[2] - p_l[1],
            nr[:, 0, None] * p_r[2] - p_r[0],
            nr[:, 1, None] * p_r[2] - p_r[1],
        ],
        axis=1,
    )
    _, _, vt = np.linalg.svd(a)
    hom = vt[:, -1, :]
    x = hom[:, :3] / hom[:, 3:4]
    # Measurements in ideal pixels of each camera (K applied to the normalised points).
    meas = np.concatenate([_to_px(nl, k1), _to_px(nr, k2)], axis=1)  # (N, 4)
    s = _sigma2(sigma_px, n)
    wts = 1.0 / np.maximum(np.stack([s[:, 0], s[:, 0], s[:, 1], s[:, 1]], axis=1), 1e-6) ** 2
    jtj = np.zeros((n, 3, 3))
    for _ in range(max(iterations, 1)):
        pred, jac = _project_ideal(x, k1, k2, r, t)
        res = meas - pred
        jtw = jac.transpose(0, 2, 1) * wts[:, None, :]
        jtj = jtw @ jac
        step = np.linalg.solve(jtj, (jtw @ res[..., None]))[..., 0]
        x = x + step
    pred, jac = _project_ideal(x, k1, k2, r, t)
    jtw = jac.transpose(0, 2, 1) * wts[:, None, :]
    cov = np.linalg.inv(jtw @ jac)
    resid = reprojection_residuals(x, ul, ur, calibration)
    return Triangulated(np.asarray(x, dtype=np.float64), resid, np.asarray(cov, dtype=np.float64))


_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)


def _undistort(uv: FloatArray, k: FloatArray, dist: FloatArray) -> FloatArray:
    """(N, 2) normalised ideal coordinates of (N, 2) distorted px."""
    out = cv2.undistortPoints(uv.reshape(-1, 1, 2), k, dist, criteria=_CRIT)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def _to_px(norm: FloatArray, k: FloatArray) -> FloatArray:
    return np.stack(
        [k[0, 0] * norm[:, 0] + k[0, 1] * norm[:, 1] + k[0, 2], k[1, 1] * norm[:, 1] + k[1, 2]], axis=1
    )


def _project_ideal(
    x: FloatArray, k1: FloatArray, k2: FloatArray, r: FloatArray, t: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Ideal-pixel projections (N, 4) (u_l, v_l, u_r, v_r) of points (N, 3) and their Jacobian (N, 4, 3)."""
    preds = []
    jacs = []
    for k, rc, tc in ((k1, np.eye(3), np.zeros(3)), (k2, r, t)):
        xc = x @ rc.T + tc
        z = xc[:, 2]
        xn, yn = xc[:, 0] / z, xc[:, 1] / z
        u = k[0, 0] * xn + k[0, 1] * yn + k[0, 2]
        v = k[1, 1] * yn + k[1, 2]
        preds.append(np.stack([u, v], axis=1))
        dn = np.zeros((x.shape[0], 2, 3))
        dn[:, 0, 0] = 1.0 / z
        dn[:, 0, 2] = -xn / z
        dn[:, 1, 1] = 1.0 / z
        dn[:, 1, 2] = -yn / z
        kk = np.array([[k[0, 0], k[0, 1]], [0.0, k[1, 1]]])
        jacs.append(kk[None] @ dn @ rc[None])
    return np.concatenate(preds, axis=1), np.concatenate(jacs, axis=1)
