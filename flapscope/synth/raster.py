"""Image formation: exact ray casting of planar patterns, polygons, glints, blur and noise.

A pattern lies in a plane (centre C, in-plane unit axes e1, e2, camera frame). For each
pixel we undistort its position to a ray exactly (Newton's method), intersect the plane
and evaluate the pattern at the in-plane point. Pixels that an edge of the pattern may
cross (judged at the pixel centre with a conservative pixel-per-millimetre scale) are
averaged over ``ss x ss`` sub-pixel samples (an n-rooks lattice, rays interpolated from
the exact rays of the pixel corners), the rest take their centre sample. All images are
float DN (8-bit scale) until :func:`finish` adds blur, gain and noise and quantises to the
rig's 8 or 16 bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import CameraModel
from flapscope.formats.images import Image
from flapscope.synth.config import EdgeTest, RigConfig
from flapscope.synth.geometry import pixel_rays

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

_CHUNK = 1 << 20  # samples per vectorised batch, to bound memory


class Pattern(Protocol):
    """A planar pattern: DN values (NaN where the plane shows the background) and the
    in-plane distance (mm) from a point to the pattern's nearest edge."""

    def value(self, u: F64, v: F64) -> F64: ...

    def edge_mm(self, u: F64, v: F64) -> F64: ...


@dataclass(frozen=True)
class DiskPattern:
    """A uniform disk of ``radius_mm`` at the plane's centre (a marker sticker)."""

    radius_mm: float
    value_dn: float

    def value(self, u: F64, v: F64) -> F64:
        return np.where(u * u + v * v <= self.radius_mm**2, self.value_dn, np.nan)

    def edge_mm(self, u: F64, v: F64) -> F64:
        return np.asarray(np.abs(np.hypot(u, v) - self.radius_mm), dtype=np.float64)


@dataclass(frozen=True)
class Plane:
    """A plane in a camera frame: ``centre`` (3,) mm, unit in-plane axes ``e1``, ``e2``."""

    centre: F64
    e1: F64
    e2: F64

    @property
    def normal(self) -> F64:
        n = np.cross(self.e1, self.e2)
        return np.asarray(n / np.linalg.norm(n), dtype=np.float64)


def sky_value(rig: RigConfig, x: F64, y: F64) -> F64:
    """The background (ceiling) brightness, DN, at pixel positions (x, y)."""
    w, h = rig.width, rig.height
    dx = x / (w - 1) - 0.5
    dy = y / (h - 1) - 0.5
    rr = (dx * dx + dy * dy) / 0.5
    return (
        rig.sky_dn * (1.0 - rig.sky_vignetting * rr)
        + rig.sky_gradient_dn[0] * dx
        + rig.sky_gradient_dn[1] * dy
    )


def sky_image(rig: RigConfig) -> F32:
    """The whole background image (height, width) float32 DN."""
    y, x = np.mgrid[0 : rig.height, 0 : rig.width].astype(np.float64)
    return sky_value(rig, x, y).astype(np.float32)


def _plane_hits(rx: F64, ry: F64, plane: Plane) -> tuple[F64, F64, F64]:
    """In-plane (u, v) mm and depth z mm where rays (rx, ry, 1) meet ``plane``; z <= 0
    marks a miss."""
    n = plane.normal
    c = plane.centre
    denom = n[0] * rx + n[1] * ry + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(np.abs(denom) > 1e-12, float(n @ c) / denom, -1.0)
    px = lam * rx - c[0]
    py = lam * ry - c[1]
    pz = lam - c[2]
    u = px * plane.e1[0] + py * plane.e1[1] + pz * plane.e1[2]
    v = px * plane.e2[0] + py * plane.e2[1] + pz * plane.e2[2]
    return u, v, lam


def render_plane(
    camera: CameraModel,
    background: F64 | F32,
    origin: tuple[int, int],
    plane: Plane,
    pattern: Pattern,
    *,
    ss: int,
    edges: EdgeTest = "pinhole",
) -> F64:
    """``pattern`` on ``plane`` painted over ``background`` (h, w) DN, whose pixel (0, 0)
    is image pixel ``origin`` (x0, y0); returns the (h, w) float64 result, anti-aliased.

    Where the pattern is transparent a sub-sample takes its pixel's background value,
    exact for a background that is linear across a pixel (the sky) or uniform (a blade).

    ``edges`` picks the pixels an edge may cross, which are sub-sampled: "pinhole" (the
    paper presets') converts the in-plane distance to the nearest edge to pixels at 1.3 x
    the pinhole scale at the pixel's depth, which misses some pixels where foreshortening
    or strong barrel distortion stretch the plane over the image (for a disk tilted 45
    deg, its centroid moves 0.002 px; on the oblique zoo rigs 0.03 px); "jacobian" divides
    by the plane's largest extent (mm) a pixel step covers there, from the exact rays of
    the neighbouring pixels: a lower bound (to first order) of the image distance, so
    every pixel an edge crosses is sub-sampled.
    """
    x0, y0 = origin
    h, w = background.shape
    bg = np.asarray(background, dtype=np.float64)
    ys, xs = np.mgrid[y0 : y0 + h, x0 : x0 + w].astype(np.float64)
    rx, ry = pixel_rays(xs, ys, camera)
    u, v, z = _plane_hits(rx, ry, plane)
    val = np.where(z > 0, pattern.value(u, v), np.nan)
    out = np.where(np.isnan(val), bg, val)
    # A pixel's farthest point is sqrt(2)/2 px from its centre.
    if edges == "jacobian" and h >= 2 and w >= 2:
        edge_px = pattern.edge_mm(u, v) / _mm_per_px(u, v)
    else:
        # 1.3 x the pinhole scale, meant to cover foreshortening and the lens.
        fmax = max(camera.K[0][0], camera.K[1][1])
        with np.errstate(divide="ignore", invalid="ignore"):
            edge_px = pattern.edge_mm(u, v) * 1.3 * fmax / np.where(z > 0, z, np.inf)
    iy, ix = np.nonzero((edge_px < 0.75) | (z <= 0))
    if iy.size == 0 or ss <= 1:
        return out
    # An "n-rooks" lattice: ss x ss stratified samples whose ss^2 x and y positions are
    # all distinct, so an edge along a pixel row or column is resolved to 1/ss^2 px (a
    # square grid would step in 1/ss and bias corners of axis-aligned chessboards).
    i, j = np.meshgrid(np.arange(ss, dtype=np.float64), np.arange(ss, dtype=np.float64), indexing="ij")
    ox = ((i * ss + j + 0.5) / (ss * ss) - 0.5).ravel()
    oy = ((j * ss + i + 0.5) / (ss * ss) - 0.5).ravel()
    # Sub-sample rays: bilinear in the exact rays of the pixel corners (the undistortion
    # map is so smooth that this is within 2e-5 px of exact at 1024 px, 1e-5 at 2048).
    cgy, cgx = np.mgrid[0 : h + 1, 0 : w + 1].astype(np.float64)
    crx, cry = pixel_rays(cgx + (x0 - 0.5), cgy + (y0 - 0.5), camera)
    fx = ox + 0.5
    fy = oy + 0.5
    w00, w01, w10, w11 = (1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx
    per = max(1, _CHUNK // (ss * ss))
    for k in range(0, iy.size, per):
        cy = iy[k : k + per]
        cx = ix[k : k + per]
        rx = (
            crx[cy, cx][:, None] * w00
            + crx[cy, cx + 1][:, None] * w01
            + crx[cy + 1, cx][:, None] * w10
            + crx[cy + 1, cx + 1][:, None] * w11
        )
        ry = (
            cry[cy, cx][:, None] * w00
            + cry[cy, cx + 1][:, None] * w01
            + cry[cy + 1, cx][:, None] * w10
            + cry[cy + 1, cx + 1][:, None] * w11
        )
        su, sv, sz = _plane_hits(rx, ry, plane)
        vals = np.where(sz > 0, pattern.value(su, sv), np.nan)
        vals = np.where(np.isnan(vals), bg[cy, cx][:, None], vals)
        out[cy, cx] = vals.mean(axis=1)
    return out


def _mm_per_px(u: F64, v: F64) -> F64:
    """The largest in-plane distance (mm) a one-pixel step covers at each pixel: the
    larger singular value of d(u, v)/d(x, y), (h, w), by central differences of the
    pixels' exact plane hits (h, w >= 2)."""
    du_dy, du_dx = np.gradient(u)
    dv_dy, dv_dx = np.gradient(v)
    s1 = du_dx * du_dx + du_dy * du_dy + dv_dx * dv_dx + dv_dy * dv_dy
    det = du_dx * dv_dy - du_dy * dv_dx
    big = 0.5 * (s1 + np.sqrt(np.maximum(s1 * s1 - 4.0 * det * det, 0.0)))
    return np.asarray(np.sqrt(np.maximum(big, 1e-300)), dtype=np.float64)


def fill_polygon(image: F32, polygon_px: F64, value: float) -> None:
    """Paint ``value`` inside a polygon (N, 2) px (x, y) with OpenCV's anti-aliased fill,
    blending by coverage; clipped to the image. Cheap, approximate: for large dark shapes."""
    h, w = image.shape
    pts = np.asarray(polygon_px, dtype=np.float64)
    x0 = max(math.floor(pts[:, 0].min()) - 2, 0)
    y0 = max(math.floor(pts[:, 1].min()) - 2, 0)
    x1 = min(math.ceil(pts[:, 0].max()) + 3, w)
    y1 = min(math.ceil(pts[:, 1].max()) + 3, h)
    if x1 <= x0 or y1 <= y0:
        return
    shift = 4
    fixed = np.round((pts - [x0, y0]) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
    mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    cv2.fillPoly(mask, [fixed], 255, lineType=cv2.LINE_AA, shift=shift)
    cov = mask.astype(np.float32) / np.float32(255.0)
    sub = image[y0:y1, x0:x1]
    sub *= 1.0 - cov
    sub += cov * np.float32(value)


def add_glint(image: F32, x: float, y: float, sigma_px: float, peak_dn: float) -> None:
    """Add a small bright Gaussian speck (a specular reflection) centred at (x, y) px."""
    h, w = image.shape
    r = math.ceil(4 * sigma_px)
    xi, yi = round(x), round(y)
    x0, x1 = max(xi - r, 0), min(xi + r + 1, w)
    y0, y1 = max(yi - r, 0), min(yi + r + 1, h)
    if x1 <= x0 or y1 <= y0:
        return
    gy, gx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
    spot = peak_dn * np.exp(-((gx - x) ** 2 + (gy - y) ** 2) / (2 * sigma_px**2))
    image[y0:y1, x0:x1] += spot.astype(np.float32)


def finish(image: F32, rig: RigConfig, rng: np.random.Generator | None, *, blur: bool) -> Image:
    """The image a camera records from ``image`` (h, w) float32 8-bit-scale DN: Gaussian
    PSF, the gain to ``rig.white_level`` (255 DN -> white_level), shot and read noise
    (``rng`` None: none), rounding and clipping to 0..white_level; uint8 for an 8-bit rig,
    uint16 for a 16-bit one.

    Noise is that of the same electrons whatever the depth: at gain g = white_level / 255,
    the variance in image units is g (value) 255 / full_well_e + (g read_noise_dn)^2.
    """
    img: F32 = image
    if blur and rig.blur_sigma_px > 0:
        img = np.asarray(
            cv2.GaussianBlur(img, (0, 0), sigmaX=rig.blur_sigma_px, borderType=cv2.BORDER_REFLECT),
            dtype=np.float32,
        )
    gain = rig.gain
    if gain != 1.0:
        img = img * np.float32(gain)
    if rng is not None:
        # OpenCV's generator is 5x faster than NumPy's here; it is seeded from ``rng`` on
        # this thread (OpenCV keeps one generator a thread), so frames stay reproducible.
        noise = np.empty_like(img)
        cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))
        cv2.randn(noise, np.zeros(1), np.ones(1))
        sigma = np.maximum(img, np.float32(0.0))
        sigma *= np.float32(255.0 * gain / rig.full_well_e)
        sigma += np.float32((rig.read_noise_dn * gain) ** 2)
        np.sqrt(sigma, out=sigma)
        noise *= sigma
        noise += img
        img = noise
    elif img is image:
        img = img.copy()
    np.rint(img, out=img)
    np.clip(img, 0, rig.white_level, out=img)
    if rig.bit_depth == 16:
        return img.astype(np.uint16)
    return img.astype(np.uint8)


def polygon_centroid(poly: F64) -> tuple[F64, float]:
    """Area centroid (2,) and area of a simple polygon (N, 2), by the shoelace formula."""
    x = poly[:, 0]
    y = poly[:, 1]
    xn = np.roll(x, -1)
    yn = np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * float(cross.sum())
    cx = float(((x + xn) * cross).sum()) / (6.0 * area)
    cy = float(((y + yn) * cross).sum()) / (6.0 * area)
    return np.array([cx, cy]), abs(area)
