"""The blurred-ellipse model fit: least squares of an erf edge profile, by Gauss-Newton.

The most noise-efficient centre estimator here and the slowest (a numeric Jacobian of 10
parameters per window); kept for comparison in the tests and the bench.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from flapscope.vision.windows import Floats, _grid

FloatArray = NDArray[np.float64]


def model_fit(
    v: Floats,
    cen: FloatArray,
    axes: FloatArray,
    ang: FloatArray,
    contrast: FloatArray,
    noise: FloatArray,
    mask: NDArray[np.bool_],
    blur: float,
    *,
    iterations: int = 8,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Gauss-Newton fit of b + a * Phi(dist / sigma) over the mask; centres (M, 2), their sigma, ok.

    Parameters: centre (2), inverse-square semi-axes matrix (3), blur sigma, amplitude and a
    residual background plane (3). The distance to the ellipse is the first-order one,
    (1 - rho) / |grad rho| with rho^2 = q' S q. Numeric Jacobian (central differences).
    """
    m, s, _ = v.shape
    xx, yy = _grid(s)
    th = np.radians(ang)
    a2 = np.maximum(axes[:, 0] / 2.0, 1.0) ** 2
    b2 = np.maximum(axes[:, 1] / 2.0, 1.0) ** 2
    c, sn = np.cos(th), np.sin(th)
    s11 = c * c / a2 + sn * sn / b2
    s22 = sn * sn / a2 + c * c / b2
    s12 = c * sn * (1.0 / a2 - 1.0 / b2)
    p = np.stack(
        [
            cen[:, 0],
            cen[:, 1],
            s11,
            s12,
            s22,
            np.full(m, blur),
            contrast,
            np.zeros(m),
            np.zeros(m),
            np.zeros(m),
        ],
        axis=1,
    )
    wmask = mask.reshape(m, -1).astype(np.float64)
    data = v.reshape(m, -1)
    xs, ys = xx.ravel(), yy.ravel()

    def model(q: FloatArray) -> FloatArray:
        dx = xs[None] - q[:, 0, None]
        dy = ys[None] - q[:, 1, None]
        rho2 = q[:, 2, None] * dx * dx + 2 * q[:, 3, None] * dx * dy + q[:, 4, None] * dy * dy
        rho = np.sqrt(np.maximum(rho2, 1e-12))
        gx = (q[:, 2, None] * dx + q[:, 3, None] * dy) / rho
        gy = (q[:, 3, None] * dx + q[:, 4, None] * dy) / rho
        dist = (1.0 - rho) / np.maximum(np.hypot(gx, gy), 1e-9)
        sig = np.maximum(np.abs(q[:, 5, None]), 0.2)
        edge = 0.5 * (1.0 + erf(dist / (np.sqrt(2.0) * sig)))
        return np.asarray(q[:, 6, None] * edge + q[:, 7, None] + q[:, 8, None] * (dx) + q[:, 9, None] * (dy))

    steps = np.array([1e-3, 1e-3, 1e-6, 1e-6, 1e-6, 1e-3, 1e-2, 1e-2, 1e-4, 1e-4])
    n_par = p.shape[1]
    jtj = np.zeros((m, n_par, n_par))
    for _ in range(iterations):
        r0 = (data - model(p)) * wmask
        jac = np.empty((m, n_par, data.shape[1]))
        for i in range(n_par):
            dp = np.zeros(n_par)
            dp[i] = steps[i]
            jac[:, i] = (model(p + dp) - model(p - dp)) / (2.0 * steps[i]) * wmask
        jtj = np.einsum("mik,mjk->mij", jac, jac)
        jtr = np.einsum("mik,mk->mi", jac, r0)
        damp = 1e-6 * np.einsum("mii->mi", jtj)[:, :, None] * np.eye(n_par)[None]
        dp_all = np.linalg.solve(jtj + damp + np.eye(n_par)[None] * 1e-12, jtr[..., None])[..., 0]
        p = p + dp_all
    ok = (
        np.all(np.isfinite(p), axis=1)
        & (np.abs(p[:, 0] - cen[:, 0]) < 2.0)
        & (np.abs(p[:, 1] - cen[:, 1]) < 2.0)
    )
    cov_diag = np.full((m, 2), np.inf)
    good = ok & (np.linalg.cond(jtj) < 1e14)
    if good.any():
        inv = np.linalg.inv(jtj[good])
        cov_diag[good] = np.stack([inv[:, 0, 0], inv[:, 1, 1]], axis=1)
    sigma = noise * np.sqrt(np.mean(cov_diag, axis=1))
    ok &= np.isfinite(sigma)
    return p[:, :2], np.where(np.isfinite(sigma), sigma, 0.0), ok
