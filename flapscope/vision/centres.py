"""Sub-pixel centres of bright (or dark) elliptical blobs, batched over small windows.

All estimators work on a stack of equal windows, (M, S, S) float32, one candidate each,
with the candidate near the window's middle; ``origins`` (M, 2) give each window's pixel
(x, y) of its element [0, 0]. Centres come back in image pixels (x, y), OpenCV convention.

Estimators (``method``):

- ``"soft_moments"`` (default): a local background plane (robust fit to the window's rim),
  then the centroid of ``f(I - b)`` where ``f`` is a soft threshold (0 below 25 % of the
  contrast, 1 above 75 %, linear between). A blurred ellipse on a flat background is
  centrally symmetric about its centre and any pointwise ``f`` keeps that symmetry, so
  the centroid is the ellipse centre whatever the blur; the threshold makes interior and
  background pixels noise-free, so only edge pixels add noise.
- ``"moments"``: the centroid of the background-subtracted intensity inside a disk mask
  (the textbook estimator; every masked pixel adds noise, weighted by its lever arm).
- ``"edge_ellipse"``: the paper's way: sub-pixel edge points (half-contrast crossings along
  rays), a conic fitted by least squares with RANSAC to drop outlying points.
- ``"model_fit"``: least squares of a blurred-ellipse model (erf edge profile, background
  plane, eleven parameters) by Gauss-Newton; the most noise-efficient, and the slowest.

Every estimate carries its quality: full axes (px), angle of the major axis (deg), contrast
(DN), an edge residual (px RMS of half-contrast crossings about the fitted ellipse), the
local noise (DN) and an estimated standard error of the centre, sigma_px.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

FloatArray = NDArray[np.float64]
Floats = NDArray[np.floating[Any]]  # float32 or float64
Method = Literal["soft_moments", "moments", "edge_ellipse", "model_fit"]
METHODS: tuple[Method, ...] = ("soft_moments", "moments", "edge_ellipse", "model_fit")

# Soft threshold, as fractions of the contrast: 0 at or below LO, 1 at or above HI.
LO, HI = 0.10, 0.90
N_RAYS = 32


@dataclass(frozen=True)
class CentreEstimates:
    """Per-window estimates; arrays of length M. ``ok`` False where the estimate is unusable."""

    centres: FloatArray  # (M, 2) px (x, y)
    axes: FloatArray  # (M, 2) px, full major and minor axes of the half-contrast ellipse
    angle_deg: FloatArray  # (M,) deg, major axis from +x towards +y
    contrast: FloatArray  # (M,) DN, plateau minus background
    background: FloatArray  # (M,) DN at the centre
    noise: FloatArray  # (M,) DN, robust scatter of the window's rim about its plane
    residual: FloatArray  # (M,) px RMS, half-contrast edge points about the ellipse
    sigma_px: FloatArray  # (M,) px, standard error of each centre coordinate
    edge_dev: FloatArray  # (M,) px, largest edge-point distance from the ellipse
    ok: NDArray[np.bool_]  # (M,)


@lru_cache(maxsize=16)
def _grid(size: int) -> tuple[FloatArray, FloatArray]:
    """Pixel x and y (S, S) of a window, relative to its middle ((S - 1) / 2)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64) - (size - 1) / 2.0
    return xx, yy


@lru_cache(maxsize=16)
def _basis(size: int) -> FloatArray:
    """(S * S, 6) moment basis 1, x, y, x^2, y^2, xy about the window's middle."""
    xx, yy = _grid(size)
    x, y = xx.ravel(), yy.ravel()
    return np.stack([np.ones_like(x), x, y, x * x, y * y, x * y], axis=1)


@lru_cache(maxsize=16)
def _basis32(size: int) -> NDArray[np.float32]:
    return _basis(size).astype(np.float32)


def _basis_for(a: Floats) -> Floats:
    """The moment basis of ``a``'s window size in ``a``'s precision (float32 keeps matmuls cheap)."""
    s = a.shape[1]
    return _basis32(s) if a.dtype == np.float32 else _basis(s)


@lru_cache(maxsize=16)
def _rim(size: int, width: int = 2) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
    """Rim mask (S, S), plane design (n, 3) over the rim, and its pseudo-inverse (3, n)."""
    m = np.zeros((size, size), dtype=bool)
    m[:width, :] = m[-width:, :] = True
    m[:, :width] = m[:, -width:] = True
    xx, yy = _grid(size)
    a = np.stack([np.ones(int(m.sum())), xx[m], yy[m]], axis=1)
    return m, a, np.linalg.pinv(a)


def background_planes(windows: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Planes (M, 3) (b0, bx, by about the window's middle) fitted robustly to each window's rim; noise (M,).

    Least squares over the rim; where some rim pixels lie more than 3 robust sigmas off
    (a neighbour or an edge crossing the rim) the plane is fitted again without them.
    Noise is the robust scatter (1.4826 MAD) of the rim about the plane, DN.
    """
    rim, a, pinv = _rim(windows.shape[1])
    v = windows[:, rim].astype(np.float64)
    coef = v @ pinv.T
    res = v - coef @ a.T
    noise = np.maximum(1.4826 * np.median(np.abs(res), axis=1), 0.3)
    out = np.abs(res) > 3.0 * noise[:, None] + 1.0
    bad = np.flatnonzero(out.any(axis=1))
    if bad.size:
        w = (~out[bad]).astype(np.float64)
        ata = np.einsum("mk,ki,kj->mij", w, a, a) + np.eye(3)[None] * 1e-6
        atb = np.einsum("mk,ki,mk->mi", w, a, v[bad])
        coef[bad] = np.linalg.solve(ata, atb[..., None])[..., 0]
    return coef, noise


def ring_planes(v: Floats, ring: NDArray[np.bool_]) -> tuple[FloatArray, FloatArray]:
    """Planes (M, 3) (b0, bx, by about the window's middle) fitted to the ``ring`` pixels (M, S, S); noise (M,).

    Least squares over the ring; where some ring pixels lie more than 3 RMS (+1 DN) off the
    plane (a neighbour or an edge crossing the ring) the plane is fitted again without
    them. The noise is the RMS of the kept pixels about the plane, DN.
    """
    m = v.shape[0]
    basis = _basis_for(v)
    flat = v.reshape(m, -1)
    w = ring.reshape(m, -1).astype(v.dtype)
    coef, res, noise = _plane_pass(flat, w, basis)
    out = np.abs(res) * w > (3.0 * noise + 1.0)[:, None]
    bad = np.flatnonzero(out.any(axis=1))
    if bad.size:
        wb = w[bad] * ~out[bad]
        coef[bad], _, noise[bad] = _plane_pass(flat[bad], wb, basis)
    return coef, np.maximum(noise, 0.3)


def _plane_pass(flat: Floats, w: Floats, basis: Floats) -> tuple[FloatArray, Floats, FloatArray]:
    mom = (w @ basis).astype(np.float64)  # sums of 1, x, y, x^2, y^2, xy over the kept pixels
    ata = mom[:, [0, 1, 2, 1, 3, 5, 2, 5, 4]].reshape(-1, 3, 3) + np.eye(3)[None] * 1e-6
    atb = ((w * flat) @ basis[:, :3]).astype(np.float64)
    coef = np.asarray(np.linalg.solve(ata, atb[..., None])[..., 0], dtype=np.float64)
    res = flat - coef.astype(flat.dtype) @ basis[:, :3].T
    noise = np.sqrt((w * res * res).sum(axis=1) / np.maximum(mom[:, 0], 1.0)).astype(np.float64)
    return coef, res, noise


def _subtract_plane(windows: Floats, coef: FloatArray) -> Floats:
    m, s, _ = windows.shape
    plane = (coef.astype(windows.dtype) @ _basis_for(windows)[:, :3].T).reshape(m, s, s)
    return np.asarray(windows - plane)


def _moments(weights: Floats) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Zeroth moment (M,), centroid (M, 2) about the window middle, full axes (M, 2), angle (M,) deg."""
    raw = (weights.reshape(weights.shape[0], -1) @ _basis_for(weights)).astype(np.float64)
    m0 = raw[:, 0]
    safe = np.where(m0 > 0, m0, 1.0)
    cx, cy = raw[:, 1] / safe, raw[:, 2] / safe
    mxx = raw[:, 3] / safe - cx * cx
    myy = raw[:, 4] / safe - cy * cy
    mxy = raw[:, 5] / safe - cx * cy
    tr = mxx + myy
    det = np.sqrt(np.maximum(((mxx - myy) / 2.0) ** 2 + mxy**2, 0.0))
    l1, l2 = np.maximum(tr / 2.0 + det, 0.0), np.maximum(tr / 2.0 - det, 0.0)
    axes = 4.0 * np.sqrt(np.stack([l1, l2], axis=1))  # uniform ellipse: lambda = (axis/4)^2
    angle = 0.5 * np.degrees(np.arctan2(2.0 * mxy, mxx - myy))
    return m0, np.stack([cx, cy], axis=1), axes, angle


def _bilinear(v: Floats, x: FloatArray, y: FloatArray) -> FloatArray:
    """Sample windows v (M, S, S) at window coordinates x, y (M, ...), bilinear, clamped to each window.

    The windows are stacked into one (M * S, S) image for a single ``cv2.remap`` call
    (float maps on a float image interpolate in floating point).
    """
    m, s, _ = v.shape
    shape = x.shape
    xs = np.clip(x, 0.0, s - 1.001).reshape(m, -1)
    ys = np.clip(y, 0.0, s - 1.001).reshape(m, -1) + (np.arange(m) * s)[:, None]
    big = np.ascontiguousarray(v, dtype=np.float32).reshape(m * s, s)
    out = cv2.remap(big, xs.astype(np.float32), ys.astype(np.float32), cv2.INTER_LINEAR)
    return np.asarray(out, dtype=np.float64).reshape(shape)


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
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Radial deviations of the half-contrast edge from the moment ellipse: RMS (M,), largest (M,), valid rays (M, K).

    Rays from each centre are searched for the crossing within ``band`` px of the moment
    ellipse; the mean radial offset (blur and threshold widen the moment ellipse a little,
    evenly) is removed, so what is left measures the shape: a cut, a bump or a neighbour.
    """
    expect = ellipse_radii(axes, angle_deg)
    pts, valid = edge_points(v, centres, contrast, np.maximum(expect - band, 0.5), expect + band)
    r = np.hypot(pts[..., 0] - centres[:, None, 0], pts[..., 1] - centres[:, None, 1])
    dev = (r - expect) * valid
    n = np.maximum(valid.sum(axis=1), 1)
    dev = (dev - (dev.sum(axis=1) / n)[:, None]) * valid
    rms = np.sqrt((dev**2).sum(axis=1) / n)
    return rms, np.abs(dev).max(axis=1), valid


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


def estimate_centres(
    windows: NDArray[np.float32],
    origins: NDArray[np.intp],
    *,
    method: Method = "soft_moments",
    dark: bool = False,
    blur_hint_px: float = 0.7,
    radius_hint_px: FloatArray | None = None,
) -> CentreEstimates:
    """Centres and quality of one blob per window; see the module docstring for the methods.

    ``windows`` (M, S, S) float32 DN, ``origins`` (M, 2) int pixel (x, y) of each window's
    [0, 0]; the blob should lie within a few pixels of the window's middle. ``dark`` inverts
    the polarity (dark blobs on a bright ground). ``blur_hint_px`` is the expected edge blur
    (Gaussian sigma, px), used to size the masks. ``radius_hint_px`` (M,), if given, bounds
    where the blob's core is looked for (a disk of that radius about the window's middle),
    so that something brighter nearby (sky past a blade's edge) cannot pose as the blob.

    Steps: a provisional ground (the window's 20th percentile) and the blob's core (pixels
    above 65 % of the peak) give a seed centre and radius; a ring just outside the blob
    gives the local background plane and the noise, so that a brighter ground a few pixels
    off (the sky beyond a blade's edge) is never mistaken for the marker's own ground; the
    chosen estimator then works within a disk mask just larger than the blob.
    """
    if method not in METHODS:
        raise ValueError(f"unknown centre method {method!r}; choose one of {', '.join(METHODS)}")
    m, s, _ = windows.shape
    w = np.asarray(-windows if dark else windows, dtype=np.float32)
    flat = w.reshape(m, -1)
    ground = np.partition(flat, s * s // 5, axis=1)[:, s * s // 5]
    xx, yy = _grid(s)
    x1, y1 = xx[0].astype(np.float32)[None, None, :], yy[:, 0].astype(np.float32)[None, :, None]
    if radius_hint_px is None:
        near = np.ones((1, s, s), dtype=bool)
        peak = flat.max(axis=1)
    else:
        rh = np.asarray(radius_hint_px, dtype=np.float32)[:, None, None]
        r2 = x1**2 + y1**2
        near = r2 <= rh**2
        peak = np.where(r2 <= (0.5 * rh) ** 2, w, -np.inf).reshape(m, -1).max(axis=1)
    core = ((w > (ground + 0.65 * (peak - ground))[:, None, None]) & near).astype(np.float32)
    n_core, c_seed, _, _ = _moments(core)
    r_core = np.sqrt(n_core / np.pi)
    cs = c_seed.astype(np.float32)
    d2 = (x1 - cs[:, 0, None, None]) ** 2 + (y1 - cs[:, 1, None, None]) ** 2
    r_mask = r_core + 0.8 + 2.5 * blur_hint_px
    r_ring = np.minimum(r_mask + 1.5, (s - 1) / 2.0)
    rm2 = (r_mask**2).astype(np.float32)[:, None, None]
    mask = d2 <= rm2
    ring = (d2 > rm2) & (d2 <= (r_ring**2).astype(np.float32)[:, None, None])
    # Ring pixels clearly brighter than the ground (a neighbour, sky past an edge) never count.
    ring &= w < (ground + 0.25 * (peak - ground))[:, None, None]
    coef, noise = ring_planes(w, ring)
    v = _subtract_plane(w, coef)
    interior = (
        d2 <= (np.maximum(r_core - 1.0 - blur_hint_px, 0.5 * r_core) ** 2).astype(np.float32)[:, None, None]
    )
    contrast = (v * interior).sum(axis=(1, 2)) / np.maximum(interior.sum(axis=(1, 2)), 1)
    ok = (contrast > 5.0 * noise) & (n_core >= 3) & (r_ring > r_mask + 0.9)
    safe_c = np.where(contrast > 0, contrast, 1.0)
    scale = 1.0 / ((HI - LO) * safe_c)
    lo32 = (LO * safe_c).astype(np.float32)[:, None, None]
    fm = np.clip((v - lo32) * scale.astype(np.float32)[:, None, None], 0.0, 1.0) * mask
    m0, cen, axes, ang = _moments(fm)
    ok &= m0 > 1.0
    # sigma of the soft-moment centroid: only ramp pixels (0 < f < 1) carry noise.
    ramp = (((fm > 0) & (fm < 1)).reshape(m, -1).astype(np.float32) @ _basis32(s)).astype(np.float64)
    lever = (ramp[:, 3] + ramp[:, 4]) / 2.0 - (ramp[:, 1] * cen[:, 0] + ramp[:, 2] * cen[:, 1])
    lever += ramp[:, 0] * (cen[:, 0] ** 2 + cen[:, 1] ** 2) / 2.0
    sigma = noise * scale * np.sqrt(np.maximum(lever, 0.0)) / np.where(m0 > 0, m0, 1.0)
    # The shape check for every method: the half-contrast edge against the moment ellipse.
    resid, e_dev, valid = edge_check(v * mask, cen, axes, ang, contrast, 2.0)
    ok &= valid.sum(axis=1) >= N_RAYS * 3 // 4
    if method == "moments":
        vm = v * mask
        m0v, cen, _, _ = _moments(vm)
        ok &= m0v > 0
        lev = (mask.reshape(m, -1).astype(np.float32) @ _basis32(s)).astype(np.float64)
        lv = (lev[:, 3] + lev[:, 4]) / 2.0 - (lev[:, 1] * cen[:, 0] + lev[:, 2] * cen[:, 1])
        lv += lev[:, 0] * (cen[:, 0] ** 2 + cen[:, 1] ** 2) / 2.0
        sigma = noise * np.sqrt(np.maximum(lv, 0.0)) / np.maximum(m0v, 1e-9)
    elif method == "edge_ellipse":
        semi_minor = axes[:, 1] / 2.0
        r_in = np.maximum(semi_minor - 2.0 * blur_hint_px - 1.5, 0.4 * semi_minor)
        r_out = np.minimum(axes[:, 0] / 2.0 + 2.5 * blur_hint_px + 1.0, r_mask)
        pts, valid = edge_points(v * mask, cen, contrast, r_in, r_out)
        rng = np.random.default_rng(12345)
        inl = ransac_edges(pts, valid, tol_px=0.25, rng=rng)
        e_cen, e_axes, e_ang, resid, e_dev, e_ok = fit_conics(pts, inl.astype(np.float64))
        ok &= e_ok & (inl.sum(axis=1) >= N_RAYS // 2)
        cen, axes, ang = e_cen, e_axes, e_ang
        sigma = np.sqrt(2.0 / np.maximum(inl.sum(axis=1), 1)) * np.maximum(resid, 1e-3)
    elif method == "model_fit":
        cen, sigma, fit_ok = _model_fit(v, cen, axes, ang, contrast, noise, mask, blur_hint_px)
        ok &= fit_ok
    ok &= np.all(np.isfinite(cen), axis=1)
    return CentreEstimates(
        centres=cen + origins.astype(np.float64) + (s - 1) / 2.0,
        axes=axes,
        angle_deg=np.mod(ang, 180.0),
        contrast=contrast,
        background=coef[:, 0] * (-1.0 if dark else 1.0),
        noise=noise,
        residual=resid,
        sigma_px=sigma,
        edge_dev=e_dev,
        ok=ok,
    )


def _model_fit(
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


def extract_windows(
    image: NDArray[np.generic], centres: FloatArray, size: int
) -> tuple[NDArray[np.float32], NDArray[np.intp], NDArray[np.bool_]]:
    """Windows (M, size, size) float32 around (M, 2) px centres (x, y); origins (M, 2); inside (M,).

    A window that would leave the image is shifted inside it (``inside`` False when it
    had to be; the blob may then be cut by the image edge).
    """
    h, w = image.shape[:2]
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    ox = np.rint(c[:, 0] - (size - 1) / 2.0).astype(np.intp)
    oy = np.rint(c[:, 1] - (size - 1) / 2.0).astype(np.intp)
    inside = (ox >= 0) & (oy >= 0) & (ox + size <= w) & (oy + size <= h)
    ox = np.clip(ox, 0, max(w - size, 0))
    oy = np.clip(oy, 0, max(h - size, 0))
    idx_y = oy[:, None] + np.arange(size)[None, :]
    idx_x = ox[:, None] + np.arange(size)[None, :]
    win = image[idx_y[:, :, None], idx_x[:, None, :]].astype(np.float32)
    return win, np.stack([ox, oy], axis=1), inside


def refine_circle_centres(
    image: NDArray[np.generic],
    approx_centres: FloatArray,
    *,
    dark: bool = True,
    method: Method = "soft_moments",
    window: int | None = None,
    blur_hint_px: float = 1.0,
) -> FloatArray:
    """(K, 2) px (x, y): sub-pixel centres of the circles near ``approx_centres`` (K, 2) px.

    For calibration targets: dark circles on white by default. The window is the median
    nearest-neighbour spacing of the approximate centres (11 to 96 px) unless given. A
    centre that cannot be refined (its estimate fails, or it lands more than a third of
    the window from its seed) keeps its approximate position.
    """
    approx = np.asarray(approx_centres, dtype=np.float64).reshape(-1, 2)
    if approx.shape[0] == 0:
        return approx.copy()
    img = image if image.ndim == 2 else image.mean(axis=2)
    if window is None:
        if approx.shape[0] > 1:
            d = np.hypot(*(approx[:, None, :] - approx[None, :, :]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            spacing = float(np.median(d.min(axis=1)))
        else:
            spacing = 40.0
        window = int(np.clip(round(spacing), 11, 96))
    win, origins, _ = extract_windows(img, approx, window)
    est = estimate_centres(win, origins, method=method, dark=dark, blur_hint_px=blur_hint_px)
    good = est.ok & (np.hypot(*(est.centres - approx).T) < window / 3.0)
    return np.asarray(np.where(good[:, None], est.centres, approx), dtype=np.float64)
