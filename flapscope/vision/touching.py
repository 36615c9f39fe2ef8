"""Touching markers: split one blob into its disks and measure each from its own edge.

The paper segments with a marker-controlled watershed; so do we, but only for the rare
window whose blob failed as a single disk. Seeds are the maxima of the distance transform
of the half-contrast mask (one per disk, merged when closer than a radius); the watershed
(``cv2.watershed``) labels each disk's pixels. Each part's centre comes from half-contrast
edge points along rays from its seed, keeping only points well away from the other parts
(the neighbour's blur spills over the contact), with RANSAC on the conic and a least-squares
fit on its inliers, once more from the fitted centre so that the rays are symmetric.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.vision.detections import Detections
from flapscope.vision.edges import edge_points, fit_conics, ransac_edges
from flapscope.vision.options import DetectOptions
from flapscope.vision.windows import ring_planes

FloatArray = NDArray[np.float64]

N_RAYS_SPLIT = 48


def _seeds(mask: NDArray[np.uint8]) -> tuple[FloatArray, float]:
    """Seeds (k, 2) window px (x, y) at distance-transform maxima of ``mask``; the largest distance."""
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    r = float(dist.max())
    if r < 2.0:
        return np.zeros((0, 2)), r
    peak = (dist >= cv2.dilate(dist, np.ones((5, 5), np.uint8)) - 1e-3) & (dist > 0.35 * r)
    n, labels, _stats, cents = cv2.connectedComponentsWithStats(peak.astype(np.uint8), connectivity=8)
    pts = cents[1:]
    strength = np.array([dist[labels == i].max() for i in range(1, n)])
    order = np.argsort(-strength)
    seeds: list[FloatArray] = []
    for i in order:
        if all(np.hypot(*(pts[i] - s)) > r for s in seeds):
            seeds.append(pts[i])
    return np.array(seeds, dtype=np.float64).reshape(-1, 2), r


def _outward_px(
    points: FloatArray, valid: NDArray[np.bool_], centre: FloatArray, axes: FloatArray, angle_deg: float
) -> float:
    """The largest distance (px) by which a ``valid`` point of ``points`` (K, 2) lies outside the
    ellipse (``centre`` (2,), full ``axes`` (2,), ``angle_deg``), along its ray; 0 if none does."""
    rel = points - centre
    theta = np.arctan2(rel[:, 1], rel[:, 0]) - np.radians(angle_deg)
    a, b = axes[0] / 2.0, axes[1] / 2.0
    r_ell = a * b / np.sqrt((b * np.cos(theta)) ** 2 + (a * np.sin(theta)) ** 2)
    out = (np.hypot(rel[:, 0], rel[:, 1]) - r_ell)[valid]
    return max(float(out.max()), 0.0) if out.size else 0.0


def _measure_part(
    v: FloatArray,
    labels: NDArray[np.int32],
    seeds: FloatArray,
    k: int,
    contrast: float,
    r: float,
    options: DetectOptions,
    rng: np.random.Generator,
    *,
    noise: float,
    min_inliers: float = 0.5,
    hidden_only: bool = False,
) -> tuple[FloatArray, FloatArray, float, float, float] | None:
    """Centre (2,) about the window middle, axes, angle, residual and sigma of part ``k``, or None.

    None unless at least ``min_inliers`` of the rays give edge points on one ellipse; with
    ``hidden_only`` also None if any edge point (away from the other parts) lies outside that
    ellipse by more than the single-disk shape check allows (``max_edge_dev_px``, or
    ``max_edge_dev_sigmas`` edge-noise sigmas from ``noise`` DN): light was added there (a
    glint), which pulls the fit even when RANSAC drops the points it moved most; only a dark
    cover, which can only move edge points inwards, is measured round. The test also refuses
    arcs whose fit drifted off the true edge, which leaves points outside on the far side.
    """
    s = v.shape[0]
    mid = (s - 1) / 2.0
    keep_off = 1.5 + 2.5 * options.blur_hint_px
    n_parts = seeds.shape[0]
    other = ((labels >= 1) & (labels <= n_parts) & (labels != k + 1)).astype(np.uint8)
    far = cv2.distanceTransform(1 - other, cv2.DIST_L2, 5)
    centre = seeds[k] - mid
    res: tuple[FloatArray, FloatArray, float, float, int] | None = None
    for _ in range(2):
        pts, valid = edge_points(
            v[None],
            centre[None],
            np.array([contrast]),
            np.array([0.4 * r]),
            np.array([1.8 * r]),
            n_rays=N_RAYS_SPLIT,
        )
        ix = np.rint(pts[0, :, 0] + mid).astype(np.intp)
        iy = np.rint(pts[0, :, 1] + mid).astype(np.intp)
        inside = (ix >= 1) & (iy >= 1) & (ix < s - 1) & (iy < s - 1)
        valid[0] &= inside & (far[np.clip(iy, 0, s - 1), np.clip(ix, 0, s - 1)] > keep_off)
        need = int(np.ceil(min_inliers * N_RAYS_SPLIT))
        if valid.sum() < need:
            return None
        inl = ransac_edges(pts, valid, tol_px=0.15, rng=rng, n_iter=40)
        cen, axes, ang, resid, _dev, ok = fit_conics(pts, inl.astype(np.float64))
        if not ok[0] or inl.sum() < need:
            return None
        centre = cen[0]
        res = (cen[0], axes[0], float(ang[0]), float(resid[0]), int(inl.sum()))
    if res is None:
        return None
    c, ax, ang_deg, resid_px, n_in = res
    if hidden_only:
        # On the last rays, cast from the fitted centre; the edge noise as the single-disk
        # judge takes it (an erf edge of the blur hint's sigma).
        slope = contrast / (options.blur_hint_px * np.sqrt(2.0 * np.pi))
        limit = max(options.max_edge_dev_px, options.max_edge_dev_sigmas * noise / max(slope, 1e-9))
        if _outward_px(pts[0], valid[0], c, ax, ang_deg) > limit:
            return None
    ratio = ax[1] / max(ax[0], 1e-9)
    if not (options.min_diameter_px <= ax[0] <= options.max_diameter_px) or ratio < options.min_axis_ratio:
        return None
    if resid_px > options.max_edge_dev_px:
        return None
    return c, ax, ang_deg % 180.0, resid_px, max(resid_px, 1e-3) * float(np.sqrt(2.0 / n_in))


def split_touching(
    window: NDArray[np.float32],
    origin: NDArray[np.intp],
    contrast: float,
    noise: float,
    options: DetectOptions,
    *,
    expected_axes: tuple[float, float] | None = None,
) -> Detections | None:
    """The disks of one failed blob (centres, axes, angles, contrasts, residuals, sigmas), or None.

    ``window`` (S, S) float32 DN, ``origin`` its pixel (x, y); ``contrast`` and ``noise`` (DN,
    the frame's typical noise rather than a ring's inflated one) as the single-disk estimator
    measured them. Two or three touching disks are split and each measured from its own edge;
    a part cut by the window's edge is left to its own candidate's window. A single disk
    partly hidden (a straight cut, a bump) is measured from the arc that remains when at least
    70 % of its rays lie on one ellipse of the frame's marker size (``expected_axes``: full
    major and minor axes, px, +-15 %) and no edge point lies outside that ellipse by more than
    the single-disk shape check allows (a glint on the rim). None when nothing can be measured
    that well.
    """
    s = window.shape[0]
    # The ground: a plane through the window's dark pixels only (not the markers, not the
    # sky past a blade's edge, not a glint), as the single-disk estimator takes it.
    w = window.astype(np.float64)
    ground = float(np.percentile(w, 20.0))
    q = s // 4
    peak = float(w[q : s - q, q : s - q].max())
    dark = w < ground + 0.25 * (peak - ground)
    coef, _ = ring_planes(w[None], dark[None])
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float64) - (s - 1) / 2.0
    v = w - (coef[0, 0] + coef[0, 1] * xx + coef[0, 2] * yy)
    mask = (v > 0.5 * contrast).astype(np.uint8)
    seeds, r = _seeds(mask)
    if not 1 <= seeds.shape[0] <= 3:
        return None
    n_measure = seeds.shape[0]
    if seeds.shape[0] >= 2:
        markers = np.zeros((s, s), dtype=np.int32)
        markers[v < 0.1 * contrast] = seeds.shape[0] + 1
        for k, (x, y) in enumerate(seeds):
            cv2.circle(markers, (round(x), round(y)), 1, k + 1, -1)
        grey = np.clip(v / max(contrast, 1e-9) * 200.0, 0, 255).astype(np.uint8)
        labels = np.asarray(cv2.watershed(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), markers), dtype=np.int32)
    else:
        # One whole disk and the cut-off part of a neighbour (its own window measures it):
        # the parts are the connected pieces of the half-contrast mask.
        n_comp, comp = cv2.connectedComponents(mask, connectivity=8)
        own = comp[round(float(seeds[0, 1])), round(float(seeds[0, 0]))]
        if own == 0:
            return None
        # A piece under 30 % of the disk's area is no neighbour marker (a glint, a speck):
        # leave it in view, so that the check for added light sees it.
        areas = np.bincount(comp.ravel(), minlength=n_comp)
        big = (areas >= 0.3 * areas[own]) & (np.arange(n_comp) != own)
        big[0] = False
        comp = np.where(big[comp] | (comp == own), comp, 0)
        alone = not np.any((comp != own) & (comp != 0))
        if alone and expected_axes is None:
            return None
        labels = np.where(comp == own, 1, np.where(comp != 0, 2, 0)).astype(np.int32)
        seeds = np.vstack([seeds, seeds])  # part 2 (the neighbour's piece) is not measured here
        n_measure = 1
    mid = (s - 1) / 2.0
    out: list[tuple[float, ...]] = []
    rng = np.random.default_rng(7)
    alone = n_measure == 1 and not np.any(labels == 2)
    for k in range(n_measure):
        part = _measure_part(
            v,
            labels,
            seeds,
            k,
            contrast,
            r,
            options,
            rng,
            min_inliers=0.7 if alone else 0.5,
            hidden_only=alone,
            noise=noise,
        )
        if part is not None and expected_axes is not None:
            ax = part[1]
            if abs(ax[0] / expected_axes[0] - 1.0) > 0.15 or abs(ax[1] / expected_axes[1] - 1.0) > 0.15:
                part = None
        if part is not None:
            c, ax, ang_deg, resid_px, sigma = part
            out.append(
                (
                    c[0] + mid + origin[0],
                    c[1] + mid + origin[1],
                    ax[0],
                    ax[1],
                    ang_deg,
                    contrast,
                    resid_px,
                    sigma,
                )
            )
    if not out:
        return None
    arr = np.array(out, dtype=np.float64)
    return Detections(arr[:, 0:2], arr[:, 2:4], arr[:, 4], arr[:, 5], arr[:, 6], arr[:, 7])


__all__ = ["N_RAYS_SPLIT", "split_touching"]
