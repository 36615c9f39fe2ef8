"""Edge points of blobs along rays, conics fitted to them (with RANSAC), and the edge shape check.

Points are the half-contrast crossings of rays from a centre (sub-pixel by linear
interpolation between samples 0.5 px apart); conics are fitted by linear least squares
normalised on the x^2 term, in coordinates centred on each point set.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flapscope.vision.windows import Floats, _bilinear

FloatArray = NDArray[np.float64]

N_RAYS = 24


def _ray_dirs(n_rays: int) -> FloatArray:
    theta = np.arange(n_rays) * (2.0 * np.pi / n_rays)
    return np.stack([np.cos(theta), np.sin(theta)], axis=1)


def edge_points(
    v: Floats,
    centres: FloatArray,
    contrast: FloatArray,
    r_in: FloatArray,
    r_out: FloatArray,
    *,
    n_rays: int = N_RAYS,
    step: float = 0.5,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Half-contrast crossings (M, n_rays, 2) along rays from ``centres``; valid (M, n_rays).

    ``centres`` (M, 2) and the points are about the window's middle, px. Ray k of window m
    is sampled every ``step`` px from ``r_in`` (M,) or (M, n_rays), which must lie inside
    the blob, to ``r_out`` (same shapes); the first sample below half the contrast marks
    the crossing, placed by linear interpolation with the sample before it. A ray without
    a crossing is invalid.
    """
    m, s, _ = v.shape
    dirs = _ray_dirs(n_rays)
    r0 = np.broadcast_to(np.asarray(r_in, dtype=np.float64).reshape(m, -1), (m, n_rays))
    r1 = np.broadcast_to(np.asarray(r_out, dtype=np.float64).reshape(m, -1), (m, n_rays))
    n_steps = int(np.ceil(float(np.max(r1 - r0)) / step)) + 2
    radii = r0[..., None] + np.arange(n_steps) * step  # (M, K, n_steps)
    mid = (s - 1) / 2.0
    px = centres[:, None, None, 0] + mid + dirs[None, :, None, 0] * radii
    py = centres[:, None, None, 1] + mid + dirs[None, :, None, 1] * radii
    prof = _bilinear(v, px, py) - 0.5 * contrast[:, None, None]
    below = (prof < 0) & (radii <= r1[..., None])
    below[..., 0] = False
    first = np.argmax(below, axis=2)
    valid = below.any(axis=2)
    k = np.maximum(first, 1)
    p_in = np.take_along_axis(prof, (k - 1)[..., None], axis=2)[..., 0]
    p_out = np.take_along_axis(prof, k[..., None], axis=2)[..., 0]
    valid &= p_in > 0
    frac = p_in / np.where(valid, p_in - p_out, 1.0)
    r = r0 + (k - 1 + frac) * step
    pts = centres[:, None, :] + r[..., None] * dirs[None, :, :]
    return pts, valid


def ellipse_radii(axes: FloatArray, angle_deg: FloatArray, n_rays: int = N_RAYS) -> FloatArray:
    """(M, n_rays) px: distance from the centre to the ellipse (full axes (M, 2), angle) along each ray."""
    theta = np.arange(n_rays) * (2.0 * np.pi / n_rays)
    a = np.maximum(axes[:, 0:1] / 2.0, 1e-6)
    b = np.maximum(axes[:, 1:2] / 2.0, 1e-6)
    t = theta[None, :] - np.radians(angle_deg)[:, None]
    return np.asarray(a * b / np.sqrt((b * np.cos(t)) ** 2 + (a * np.sin(t)) ** 2))


def edge_check(
    v: Floats,
    centres: FloatArray,
    axes: FloatArray,
    angle_deg: FloatArray,
    contrast: FloatArray,
    band: float,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray]:
    """Radial deviations of the half-contrast edge from the moment ellipse.

    Returns their RMS (M,) px, the largest (M,) px, the valid rays (M, K), and the shift
    (M,) px between the moment centre and the edge's own centre (the first Fourier term of
    the deviations round the rim). Rays from each centre are searched for the crossing
    within ``band`` px of the moment ellipse; the mean radial offset (blur and threshold
    widen the moment ellipse a little, evenly) is removed, so what is left measures the
    shape: a cut, a bump, a neighbour, or light that moved the moments but not the edge.
    """
    expect = ellipse_radii(axes, angle_deg)
    pts, valid = edge_points(v, centres, contrast, np.maximum(expect - band, 0.5), expect + band)
    r = np.hypot(pts[..., 0] - centres[:, None, 0], pts[..., 1] - centres[:, None, 1])
    dev = (r - expect) * valid
    n = np.maximum(valid.sum(axis=1), 1)
    dev = (dev - (dev.sum(axis=1) / n)[:, None]) * valid
    rms = np.sqrt((dev**2).sum(axis=1) / n)
    dirs = _ray_dirs(dev.shape[1])
    shift = np.hypot(*((2.0 / n)[:, None] * (dev @ dirs)).T)
    return rms, np.abs(dev).max(axis=1), valid, np.asarray(shift, dtype=np.float64)


def fit_conics(
    points: FloatArray, weights: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Weighted least-squares ellipses through (M, K, 2) points.

    Returns centres (M, 2), full axes (M, 2) px, angle (M,) deg, residual (M,) px RMS,
    largest point distance (M,) px, ok (M,).

    The conic x^2 + B xy + C y^2 + D x + E y + F = 0 (normalised on A, which cannot vanish
    for an ellipse) is solved in coordinates centred on each point set's mean; the residual
    is the RMS over weighted points of the algebraic distance divided by the gradient norm
    (a first-order geometric distance).
    """
    w = weights.astype(np.float64)
    nw = np.maximum(w.sum(axis=1), 1e-12)
    mean = (points * w[..., None]).sum(axis=1) / nw[:, None]
    q = points - mean[:, None, :]
    x, y = q[..., 0], q[..., 1]
    design = np.stack([x * y, y * y, x, y, np.ones_like(x)], axis=2)
    rhs = -(x * x)
    ata = np.einsum("mk,mki,mkj->mij", w, design, design) + np.eye(5)[None] * 1e-9
    atb = np.einsum("mk,mki,mk->mi", w, design, rhs)
    p = np.linalg.solve(ata, atb[..., None])[..., 0]
    ok = np.all(np.isfinite(p), axis=1) & (nw >= 5.0)
    b, c, d, e, f = (p[:, i] for i in range(5))
    den = 4.0 * c - b * b
    ok &= den > 1e-12
    den = np.where(ok, den, 1.0)
    x0 = (b * e - 2.0 * c * d) / den
    y0 = (b * d - 2.0 * e) / den
    # Axes from the quadratic form at the centre: [1 b/2; b/2 c] (u) = -F0
    f0 = f + (d * x0 + e * y0) / 2.0
    tr = 1.0 + c
    disc = np.sqrt(np.maximum(((1.0 - c) / 2.0) ** 2 + (b / 2.0) ** 2, 0.0))
    l_small, l_big = tr / 2.0 - disc, tr / 2.0 + disc
    ok &= (l_small > 0) & (-f0 > 0)
    safe_small = np.where(ok, l_small, 1.0)
    safe_big = np.where(ok, l_big, 1.0)
    scale = np.where(ok, -f0, 1.0)
    axes = 2.0 * np.sqrt(np.stack([scale / safe_small, scale / safe_big], axis=1))
    angle = 0.5 * np.degrees(np.arctan2(b, 1.0 - c))
    alg = x * x + b[:, None] * x * y + c[:, None] * y * y + d[:, None] * x + e[:, None] * y + f[:, None]
    gx = 2.0 * x + b[:, None] * y + d[:, None]
    gy = b[:, None] * x + 2.0 * c[:, None] * y + e[:, None]
    dist = alg / np.maximum(np.hypot(gx, gy), 1e-12)
    resid = np.sqrt((w * dist**2).sum(axis=1) / nw)
    maxdev = np.max(np.abs(dist) * (w > 0), axis=1)
    centres = mean + np.stack([x0, y0], axis=1)
    return centres, axes, angle, resid, maxdev, ok


def ransac_edges(
    pts: FloatArray, valid: NDArray[np.bool_], *, tol_px: float, rng: np.random.Generator, n_iter: int = 24
) -> NDArray[np.bool_]:
    """Inlier masks (M, K) of conic RANSAC on edge points: 6-point samples, consensus within ``tol_px``.

    All ``n_iter`` samples of all M point sets are fitted in one batch.
    """
    m, k, _ = pts.shape
    keys = rng.random((m, n_iter, k)) + (~valid)[:, None, :] * 2.0
    pick = np.argsort(keys, axis=2)[..., :6]
    w = np.zeros((m, n_iter, k))
    np.put_along_axis(w, pick, 1.0, axis=2)
    w *= valid[:, None, :]
    rep = np.repeat(pts, n_iter, axis=0)  # (M * n_iter, K, 2)
    wf = w.reshape(m * n_iter, k)
    ok = fit_conics(rep, wf)[5]
    inl = (_inliers(rep, wf, tol_px) & ok[:, None]).reshape(m, n_iter, k) & valid[:, None, :]
    best = np.argmax(inl.sum(axis=2), axis=1)
    out = inl[np.arange(m), best]
    none = out.sum(axis=1) == 0
    out[none] = valid[none]
    return np.asarray(out)


def _inliers(pts: FloatArray, w: FloatArray, tol_px: float) -> NDArray[np.bool_]:
    """Points (M, K) within ``tol_px`` of the conic fitted to the weighted points."""
    nw = np.maximum(w.sum(axis=1), 1e-12)
    mean = (pts * w[..., None]).sum(axis=1) / nw[:, None]
    q = pts - mean[:, None, :]
    x, y = q[..., 0], q[..., 1]
    design = np.stack([x * y, y * y, x, y, np.ones_like(x)], axis=2)
    ata = np.einsum("mk,mki,mkj->mij", w, design, design) + np.eye(5)[None] * 1e-9
    atb = np.einsum("mk,mki,mk->mi", w, design, -(x * x))
    p = np.linalg.solve(ata, atb[..., None])[..., 0]
    alg = x * x + np.einsum("mki,mi->mk", design, p)
    gx = 2.0 * x + p[:, None, 0] * y + p[:, None, 2]
    gy = p[:, None, 0] * x + 2.0 * p[:, None, 1] * y + p[:, None, 3]
    return np.asarray(np.abs(alg / np.maximum(np.hypot(gx, gy), 1e-12)) < tol_px)
