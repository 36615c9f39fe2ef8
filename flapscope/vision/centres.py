"""Sub-pixel centres of bright (or dark) elliptical blobs, batched over small windows.

All estimators work on a stack of equal windows, (M, S, S) float32, one candidate each,
with the candidate near the window's middle; ``origins`` (M, 2) give each window's pixel
(x, y) of its element [0, 0]. Centres come back in image pixels (x, y), OpenCV convention.

Estimators (``method``):

- ``"soft_moments"`` (default): a local background plane (fitted to a ring just outside
  the blob), then the centroid of ``f(I - b)`` where ``f`` is a soft threshold (0 below
  10 % of the contrast, 1 above 90 %, linear between). A blurred ellipse on a flat
  background is centrally symmetric about its centre and any pointwise ``f`` keeps that
  symmetry, so the centroid is the ellipse centre (the area centroid) whatever the blur;
  the threshold makes interior and background pixels noise-free, so only edge pixels add
  noise. A narrower ramp (25-75 %) aliases when the blur is under a pixel.
- ``"moments"``: the centroid of the background-subtracted intensity inside a disk mask
  (the textbook estimator; every masked pixel adds noise, weighted by its lever arm).
- ``"edge_ellipse"``: the paper's way: sub-pixel edge points (half-contrast crossings along
  rays), a conic fitted by least squares with RANSAC to drop outlying points.
- ``"model_fit"``: least squares of a blurred-ellipse model (erf edge profile, residual
  background plane, ten parameters) by Gauss-Newton; noise-efficient and the slowest.

Measured on the paper preset (tests/unit/vision/test_centres.py, bench/detect.py): centre
RMS against the true area centroid 0.0065 px (soft moments), 0.010 (moments), 0.014
(edge ellipse, 24 rays), 0.008 (model fit), at 28, 28, 250 and 8000 us a marker.

Every estimate carries its quality: full axes (px), angle of the major axis (deg), contrast
(DN), an edge residual (px RMS of half-contrast crossings about the fitted ellipse), the
local noise (DN) and an estimated standard error of the centre, sigma_px.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from flapscope.vision.edges import N_RAYS, edge_check, edge_points, fit_conics, ransac_edges
from flapscope.vision.modelfit import model_fit
from flapscope.vision.windows import (
    _basis32,
    _grid,
    _moments,
    _r2,
    _subtract_plane,
    extract_windows,
    ring_planes,
)

FloatArray = NDArray[np.float64]
Method = Literal["soft_moments", "moments", "edge_ellipse", "model_fit"]
METHODS: tuple[Method, ...] = ("soft_moments", "moments", "edge_ellipse", "model_fit")

# Soft threshold, as fractions of the contrast: 0 at or below LO, 1 at or above HI.
LO, HI = 0.10, 0.90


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
    peak: FloatArray  # (M,) DN over the ground, the brightest pixel within the blob's mask
    edge_shift: FloatArray  # (M,) px, moment centre against the half-contrast edge's centre
    ring_bright: FloatArray  # (M,) fraction of the ring just outside the blob that is bright
    ok: NDArray[np.bool_]  # (M,)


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
    # A low quantile of a 2x-subsampled window: the ground under the blob (blade), cheaply.
    sub = w[:, ::2, ::2].reshape(m, -1)
    ground = np.partition(sub, sub.shape[1] // 5, axis=1)[:, sub.shape[1] // 5]
    xx, yy = _grid(s)
    x1, y1 = xx[0].astype(np.float32)[None, None, :], yy[:, 0].astype(np.float32)[None, :, None]
    q = s // 4
    if radius_hint_px is None:
        near = np.ones((1, s, s), dtype=bool)
    else:
        rh = np.asarray(radius_hint_px, dtype=np.float32)[:, None, None]
        near = _r2(s)[None] <= rh**2
    # The peak from the window's middle: the candidate's own blob, not something beside it.
    peak = w[:, q : s - q, q : s - q].reshape(m, -1).max(axis=1)
    core = ((w > (ground + 0.65 * (peak - ground))[:, None, None]) & near).astype(np.float32)
    n_core, c_seed, core_axes, _ = _moments(core)
    r_core = np.sqrt(n_core / np.pi)
    cs = c_seed.astype(np.float32)
    d2 = (x1 - cs[:, 0, None, None]) ** 2 + (y1 - cs[:, 1, None, None]) ** 2
    # The mask reaches just past where f vanishes (1.28 blur sigmas past the half-contrast
    # edge, which lies ~0.3 px outside the core's) along the major axis, plus 0.5 px for
    # the seed: tight, because the blade's edge (and the sky past it) can be close.
    r_mask = np.maximum(core_axes[:, 0] / 2.0, r_core) + 0.8 + 1.3 * blur_hint_px
    r_ring = np.minimum(r_mask + 1.5, (s - 1) / 2.0)
    rm2 = (r_mask**2).astype(np.float32)[:, None, None]
    mask = d2 <= rm2
    ring = (d2 > rm2) & (d2 <= (r_ring**2).astype(np.float32)[:, None, None])
    # Ring pixels clearly brighter than the ground (a neighbour, sky past an edge) never count.
    n_ring = ring.sum(axis=(1, 2))
    ring &= w < (ground + 0.12 * (peak - ground))[:, None, None]
    ring_bright = 1.0 - ring.sum(axis=(1, 2)) / np.maximum(n_ring, 1)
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
    resid, e_dev, valid, e_shift = edge_check(v * mask, cen, axes, ang, contrast, 1.5)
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
        cen, sigma, fit_ok = model_fit(v, cen, axes, ang, contrast, noise, mask, blur_hint_px)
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
        peak=(v * mask).reshape(m, -1).max(axis=1).astype(np.float64),
        edge_shift=e_shift,
        ring_bright=np.asarray(ring_bright, dtype=np.float64),
        ok=ok,
    )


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


__all__ = [
    "HI",
    "LO",
    "METHODS",
    "CentreEstimates",
    "Method",
    "estimate_centres",
    "extract_windows",
    "refine_circle_centres",
]
