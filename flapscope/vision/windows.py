"""Stacks of small windows around blobs, and the batched arithmetic every centre estimator shares.

A stack is (M, S, S) float32, one blob per window; coordinates inside a window are taken
about its middle ((S - 1) / 2), so moments stay small and well conditioned. Helpers:
window extraction, moment basis, background planes (fitted to a ring around the
blob, or any mask), weighted moments and bilinear sampling.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Floats = NDArray[np.floating[Any]]  # float32 or float64


@lru_cache(maxsize=16)
def _grid(size: int) -> tuple[FloatArray, FloatArray]:
    """Pixel x and y (S, S) of a window, relative to its middle ((S - 1) / 2)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64) - (size - 1) / 2.0
    return xx, yy


@lru_cache(maxsize=16)
def _r2(size: int) -> NDArray[np.float32]:
    """(S, S) squared distance of each pixel from the window's middle."""
    xx, yy = _grid(size)
    return np.asarray(xx**2 + yy**2, dtype=np.float32)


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


def ring_planes(v: Floats, ring: NDArray[np.bool_]) -> tuple[FloatArray, FloatArray]:
    """Planes (M, 3) (b0, bx, by about the window's middle) fitted to the ``ring`` pixels (M, S, S); noise (M,).

    Least squares over the ring, then again without the ring pixels more than 3 RMS (+1 DN)
    off the first plane (a neighbour or an edge crossing the ring). The noise is the RMS of
    the kept pixels about the plane, DN.
    """
    m = v.shape[0]
    basis = _basis_for(v)
    flat = v.reshape(m, -1)
    w = ring.reshape(m, -1).astype(v.dtype)
    coef, res, noise = _plane_pass(flat, w, basis)
    w = w * (np.abs(res) <= (3.0 * noise + 1.0)[:, None])
    coef, _, noise = _plane_pass(flat, w, basis)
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
    win = np.empty((c.shape[0], size, size), dtype=np.float32)
    for k, (x0, y0) in enumerate(zip(ox.tolist(), oy.tolist(), strict=True)):
        win[k] = image[y0 : y0 + size, x0 : x0 + size]  # slices: cheaper than one fancy index
    return win, np.stack([ox, oy], axis=1), inside
