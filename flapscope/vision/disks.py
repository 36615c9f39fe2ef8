"""Images of flat circular markers seen by a calibrated camera, rendered from first principles.

Each marker is a disk in 3D (centre, unit normal, diameter). A pixel's value is the fraction
of its area that the disk covers (supersampled: every sub-sample's ray is undistorted, cut
with the disk's plane and tested against its radius), blurred by a Gaussian point-spread
function. This serves the standard-part tool (the paper's Table 2) and the tests, which need
images whose true centres are known to a thousandth of a pixel.

Coordinates: image (x, y) in pixels with the centre of pixel (0, 0) at (0.0, 0.0); 3D points
in the camera's own frame (OpenCV: x right, y down, z along the optical axis), millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Camera:
    """A camera for rendering: intrinsics K (3, 3), OpenCV distortion, pose X_cam = R X + t."""

    K: FloatArray
    dist: FloatArray
    R: FloatArray
    t: FloatArray

    def to_camera(self, points: FloatArray) -> FloatArray:
        """(N, 3) points of the rig frame, mm, in this camera's frame."""
        return np.asarray(np.asarray(points, dtype=np.float64) @ self.R.T + self.t, dtype=np.float64)

    def project(self, points: FloatArray) -> FloatArray:
        """(N, 2) distorted pixel positions (x, y) of (N, 3) rig-frame points, mm."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 3)
        rvec, _ = cv2.Rodrigues(self.R)
        uv, _ = cv2.projectPoints(pts, rvec, self.t.reshape(3, 1), self.K, self.dist)
        return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def disk_boundaries(
    centres: FloatArray, normals: FloatArray, diameters: FloatArray | float, *, n: int = 96
) -> FloatArray:
    """(M, n, 3) points on the rims of M disks (centres (M, 3), normals (M, 3), mm)."""
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    d = np.broadcast_to(np.asarray(diameters, dtype=np.float64), (c.shape[0],))
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(nrm, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(nrm, e1)
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    rad = (d / 2.0)[:, None, None]
    ring = np.cos(phi)[None, :, None] * e1[:, None, :] + np.sin(phi)[None, :, None] * e2[:, None, :]
    return np.asarray(c[:, None, :] + rad * ring, dtype=np.float64)


def render_disks(
    image: FloatArray,
    camera: Camera,
    centres: FloatArray,
    normals: FloatArray,
    diameters: FloatArray | float,
    levels: FloatArray | float,
    *,
    blur_sigma_px: float = 0.8,
    supersample: int = 6,
) -> None:
    """Paint M disks into ``image`` (H, W) float64 in place: value -> level over the covered area.

    ``centres`` and ``normals`` are in the rig frame (mm); ``levels`` the disks' grey level
    (scalar or (M,)). A pixel ends as ``(1 - c) * old + c * level`` for coverage c, blurred.
    """
    h, w = image.shape
    cen = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    dia = np.broadcast_to(np.asarray(diameters, dtype=np.float64), (cen.shape[0],))
    lev = np.broadcast_to(np.asarray(levels, dtype=np.float64), (cen.shape[0],))
    rims = camera.project(disk_boundaries(cen, nrm, dia).reshape(-1, 3)).reshape(cen.shape[0], -1, 2)
    cen_cam = camera.to_camera(cen)
    nrm_cam = nrm @ camera.R.T
    margin = int(np.ceil(4.0 * blur_sigma_px)) + 2
    s = supersample
    offs = (np.arange(s) + 0.5) / s - 0.5
    for k in range(cen.shape[0]):
        x0 = int(np.floor(rims[k, :, 0].min())) - margin
        x1 = int(np.ceil(rims[k, :, 0].max())) + margin
        y0 = int(np.floor(rims[k, :, 1].min())) - margin
        y1 = int(np.ceil(rims[k, :, 1].max())) + margin
        if x1 < 0 or y1 < 0 or x0 >= w or y0 >= h:
            continue
        xs = (np.arange(x0, x1 + 1)[:, None] + offs[None, :]).ravel()
        ys = (np.arange(y0, y1 + 1)[:, None] + offs[None, :]).ravel()
        gx, gy = np.meshgrid(xs, ys)
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1).reshape(-1, 1, 2)
        norm = cv2.undistortPoints(pts, camera.K, camera.dist).reshape(-1, 2)
        rays = np.concatenate([norm, np.ones((norm.shape[0], 1))], axis=1)
        t = (nrm_cam[k] @ cen_cam[k]) / (rays @ nrm_cam[k])
        hit = rays * t[:, None] - cen_cam[k]
        inside = (np.einsum("ij,ij->i", hit, hit) <= (dia[k] / 2.0) ** 2) & (t > 0)
        cover = inside.reshape(y1 - y0 + 1, s, x1 - x0 + 1, s).mean(axis=(1, 3))
        if blur_sigma_px > 0:
            cover = cv2.GaussianBlur(cover, (0, 0), blur_sigma_px, borderType=cv2.BORDER_CONSTANT)
        ya, yb = max(y0, 0), min(y1 + 1, h)
        xa, xb = max(x0, 0), min(x1 + 1, w)
        c = cover[ya - y0 : yb - y0, xa - x0 : xb - x0]
        patch = image[ya:yb, xa:xb]
        patch += c * (lev[k] - patch)


def finish(
    image: FloatArray, *, noise_dn: float = 2.0, rng: np.random.Generator | None = None
) -> NDArray[np.uint8]:
    """The uint8 frame of a float image: Gaussian read noise of ``noise_dn``, rounded, clipped."""
    out = image
    if noise_dn > 0:
        gen = rng if rng is not None else np.random.default_rng(0)
        out = image + gen.normal(0.0, noise_dn, image.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
