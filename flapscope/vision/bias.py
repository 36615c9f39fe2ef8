"""The perspective bias of marker centres: a projected circle's centre is not the image of its centre.

A disk seen obliquely projects to an ellipse (a conic, before lens distortion); the centre
of that ellipse, which is what moments or an ellipse fit measure, lies off the projection of
the disk's 3D centre by an amount that grows with (radius / depth)^2 and with the tilt.
On the paper's rig (44 mm markers at 5 m, f ~ 2200 px) it is a few hundredths of a pixel:
as large as the centre error we aim for, so it is worth removing once the 3D pose is known.

The bias here is computed exactly for what the detectors measure, the area centroid of the
projected disk with lens distortion: the rim is sampled densely, projected through the full
camera model, and the centroid of the resulting polygon is taken (shoelace formula).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flapscope.vision.disks import Camera, disk_boundaries

FloatArray = NDArray[np.float64]


def polygon_centroids(polygons: FloatArray) -> FloatArray:
    """(M, 2) area centroids (x, y) of M closed polygons given as (M, n, 2) vertices, pixels."""
    p = np.asarray(polygons, dtype=np.float64)
    x, y = p[..., 0], p[..., 1]
    xn, yn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * yn - xn * y
    area = cross.sum(axis=1) / 2.0
    cx = ((x + xn) * cross).sum(axis=1) / (6.0 * area)
    cy = ((y + yn) * cross).sum(axis=1) / (6.0 * area)
    return np.stack([cx, cy], axis=1)


def projected_disk_centroids(
    camera: Camera, centres: FloatArray, normals: FloatArray, diameters: FloatArray | float, *, n: int = 32
) -> FloatArray:
    """(M, 2) area centroids in distorted pixels (x, y) of M disks (rig frame, mm) seen by ``camera``.

    The centroid of the projected regular ``n``-gon inscribed in the rim errs by a/n^2 + O(1/n^4)
    (a smooth closed curve), so the centroid of the ``n``-gon and that of the ``n/2``-gon of
    every other vertex, extrapolated (Richardson: (4 c_n - c_n/2) / 3), is the curve's to
    O(1/n^4) from ``n`` projections a disk: on the paper and small rigs with n = 32 within
    1e-6 px of a 4096-vertex rim, where the 128-gon alone is 5e-6 px off (the test's check).
    ``n``: even, at least 8 (ValueError otherwise).
    """
    if n < 8 or n % 2:
        raise ValueError(f"n must be an even number of rim points, at least 8; got {n}")
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    d = np.broadcast_to(np.asarray(diameters, dtype=np.float64), (c.shape[0],))
    rims = disk_boundaries(c, normals, d, n=n)
    uv = camera.project(rims.reshape(-1, 3)).reshape(c.shape[0], n, 2)
    return (4.0 * polygon_centroids(uv) - polygon_centroids(uv[:, ::2])) / 3.0


def centre_bias(
    camera: Camera, centres: FloatArray, normals: FloatArray, diameters: FloatArray | float
) -> FloatArray:
    """(M, 2) pixels: area centroid of each projected disk minus the projection of its centre."""
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    return projected_disk_centroids(camera, c, normals, diameters) - camera.project(c)


def correct_bias(
    centres_px: FloatArray,
    camera: Camera,
    centres_mm: FloatArray,
    normals: FloatArray,
    diameters: FloatArray | float,
) -> FloatArray:
    """(M, 2) image positions of the disks' 3D centres: measured centroids minus their bias.

    ``centres_px`` (M, 2) are measured area centroids (x, y), distorted pixels; ``centres_mm``
    (M, 3) the disks' 3D centres in the rig frame (a first triangulation is close enough:
    the bias changes by ~1e-5 px per mm), ``normals`` (M, 3) or (3,) their plane normals,
    ``diameters`` (M,) or a scalar, mm.
    """
    c = np.asarray(centres_mm, dtype=np.float64).reshape(-1, 3)
    nrm = np.broadcast_to(np.asarray(normals, dtype=np.float64), c.shape)
    return np.asarray(centres_px, dtype=np.float64) - centre_bias(camera, c, nrm, diameters)
