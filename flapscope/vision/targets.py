"""Find a calibration target in an image: chessboard corners or circle-grid centres.

A target (flapscope.formats.Target) is ``columns x rows`` points: the inner corners of a
chessboard, the centres of a symmetric circle grid (``circles``) or of an asymmetric one
(``acircles``, OpenCV's layout). :func:`target_object_points` gives their positions on the
target (mm, target frame, z = 0) and :func:`find_target` their images (pixels, (x, y)),
point for point in the same order.

Chessboard corners come from ``cv2.findChessboardCorners`` refined by ``cv2.cornerSubPix``
with a half-window of 0.3 x the smallest corner spacing in the image. On OpenCV's 13
stereo pairs (../shared/data) that gives per-camera RMS reprojection errors of 0.178 /
0.185 px, against 0.41 / 0.46 px with the fixed 11 px half-window of OpenCV's stereo sample and
0.26 / 0.25 px with ``findChessboardCornersSB`` (which also misses right09). A window that
reaches towards the neighbouring corners takes in the target's outer edge and print
defects: with the 11 px window the border corners of those photos are off by 0.53 px RMS
(0.21 px with 6 px), and past about 0.35 x the spacing the RMS climbs steeply (0.29 / 0.56
px at 0.4). On rendered boards with an ideal white margin the 0.3 window finds corners as
well as the 11 px one, within a few hundredths of a pixel of the truth.
``findChessboardCornersSB`` is kept as the fallback for boards the classic detector misses.

Circle centres come from ``cv2.findCirclesGrid``; a caller may pass ``refine`` to replace
its blob centres with a better sub-pixel estimator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Target
from flapscope.formats.images import Image

# Half-window of cornerSubPix as a fraction of the smallest corner spacing in the image
# (see the module docstring for the measurement behind it), and its bounds in pixels.
SUBPIX_WINDOW_FRACTION = 0.3
SUBPIX_WINDOW_MIN_PX = 2
SUBPIX_WINDOW_MAX_PX = 25
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.001)

# Images larger than this (pixels along the longer side) are searched for a chessboard at a
# reduced scale and refined at full resolution: the classic detector's cost grows quickly
# with the image size while the coarse positions only need to be within the subpix window.
_CHESSBOARD_SEARCH_MAX_PX = 1400

Refine = Callable[[Image, NDArray[np.float64]], NDArray[np.float64]]
"""A circle-centre refiner: (image, (K, 2) approximate centres px (x, y)) -> (K, 2) centres."""


@dataclass(frozen=True)
class TargetPoints:
    """A target found in an image.

    ``object_points``: (K, 3) float64, mm, target frame (z = 0); ``image_points``: (K, 2)
    float64, pixels, (x, y); row k of one is the image of row k of the other. ``grid`` is
    the target's (columns, rows); ``method`` says how the points were found.
    """

    object_points: NDArray[np.float64]
    image_points: NDArray[np.float64]
    grid: tuple[int, int]
    method: str


@dataclass(frozen=True)
class TargetMiss:
    """A target not found in an image, and why."""

    reason: str


Detection = TargetPoints | TargetMiss


def target_object_points(target: Target) -> NDArray[np.float64]:
    """The target's points, (K, 3) float64, mm, target frame, row by row (K = columns x rows).

    Chessboard corners and symmetric-grid centres lie at (c, r) x pitch; asymmetric-grid
    centres at ((2 c + r mod 2) x pitch, r x pitch), OpenCV's layout, in which ``pitch`` is
    the spacing between rows (a row's centres are 2 x pitch apart, and the nearest
    centres of neighbouring rows pitch x sqrt(2)).
    """
    r, c = np.mgrid[0 : target.rows, 0 : target.columns]
    r = r.ravel().astype(np.float64)
    c = c.ravel().astype(np.float64)
    x = 2.0 * c + (r % 2) if target.type == "acircles" else c
    pts = np.zeros((r.size, 3), dtype=np.float64)
    pts[:, 0] = x * target.pitch_mm
    pts[:, 1] = r * target.pitch_mm
    return pts


def find_target(image: Image, target: Target, *, refine: Refine | None = None) -> Detection:
    """The target's points in ``image`` (2-D uint8 or uint16), or a TargetMiss with the reason.

    The points are put in a canonical order among the orders the target's symmetry allows
    (its first row runs as close to the image's +x as possible, its rows follow in +y), so
    that two cameras looking at the target from nearby directions agree point for point.
    ``refine`` (circle grids only) replaces OpenCV's blob centres.
    """
    if image.ndim != 2:
        return TargetMiss(f"image has shape {image.shape}; a 2-D grayscale image is required")
    gray = _to_uint8(image)
    size = (target.columns, target.rows)
    if target.type == "chessboard":
        found = _find_chessboard(gray, size)
        if isinstance(found, str):
            return TargetMiss(found)
        points, method = found
    else:
        circles = _find_circles(gray, size, asymmetric=target.type == "acircles")
        if isinstance(circles, str):
            return TargetMiss(circles)
        points, method = circles
        if refine is not None:
            refined = np.asarray(refine(image, points.copy()), dtype=np.float64)
            if refined.shape != points.shape:
                raise ValueError(f"refine returned shape {refined.shape}, expected {points.shape}")
            if not np.all(np.isfinite(refined)):
                return TargetMiss("the circle-centre refinement failed (non-finite centres)")
            points, method = refined, method + " + refined centres"
    obj = target_object_points(target)
    order = canonical_order(points, obj, target.columns, target.rows)
    return TargetPoints(
        object_points=obj, image_points=points[order], grid=(target.columns, target.rows), method=method
    )


def symmetric_orders(object_points: NDArray[np.float64], columns: int, rows: int) -> list[NDArray[np.intp]]:
    """The relabellings of a target's points that its symmetry allows, identity first.

    Each is a permutation ``perm`` of the K = columns x rows points (row by row) such that
    ``object_points[perm]`` ((K, 3) mm) is a rigid motion of ``object_points``: a rotation or
    reflection of the (rows, columns) grid that maps the target onto itself. A detector may
    return any of them, so two images agree point for point only up to one of these.
    """
    idx = np.arange(rows * columns).reshape(rows, columns)
    candidates = [idx, idx[::-1, ::-1], idx[::-1, :], idx[:, ::-1]]
    if rows == columns:
        candidates += [idx.T, idx.T[::-1, ::-1], np.rot90(idx), np.rot90(idx, 3)]
    ref = _pair_distances(object_points)
    out: list[NDArray[np.intp]] = []
    for cand in candidates:
        perm = cand.ravel().astype(np.intp)
        if np.allclose(_pair_distances(object_points[perm]), ref, rtol=1e-9, atol=1e-9):
            out.append(perm)
    return out


def canonical_order(
    image_points: NDArray[np.float64], object_points: NDArray[np.float64], columns: int, rows: int
) -> NDArray[np.intp]:
    """Indices that put ``image_points`` ((K, 2) px, row by row) in the canonical order.

    Among the :func:`symmetric_orders` that keep the grid's handedness in the image (rows
    follow the first row clockwise, as +y follows +x), the one whose rows run closest to +x.
    """
    best = np.arange(rows * columns, dtype=np.intp)
    best_score = -np.inf
    for perm in symmetric_orders(object_points, columns, rows):
        grid = image_points[perm].reshape(rows, columns, 2)
        u = (grid[:, -1] - grid[:, 0]).mean(axis=0)
        v = (grid[-1, :] - grid[0, :]).mean(axis=0)
        if u[0] * v[1] - u[1] * v[0] <= 0:
            continue
        score = u[0] / (np.hypot(u[0], u[1]) + 1e-12)
        if score > best_score:
            best, best_score = perm, score
    return best


def _pair_distances(points: NDArray[np.float64]) -> NDArray[np.float64]:
    d = points[:, None, :] - points[None, :, :]
    return np.asarray(np.sqrt((d * d).sum(axis=2)), dtype=np.float64)


def _to_uint8(image: Image) -> NDArray[np.uint8]:
    """An 8-bit view for the detectors: 16-bit images are stretched between percentiles."""
    if image.dtype == np.uint8:
        return np.ascontiguousarray(image)  # type: ignore[return-value]
    lo, hi = np.percentile(image, [0.5, 99.5])
    if hi <= lo:
        hi = lo + 1.0
    scaled = (image.astype(np.float64) - lo) * (255.0 / (hi - lo))
    out: NDArray[np.uint8] = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
    return out


def _find_chessboard(gray: NDArray[np.uint8], size: tuple[int, int]) -> tuple[NDArray[np.float64], str] | str:
    h, w = gray.shape
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    scales = [min(1.0, _CHESSBOARD_SEARCH_MAX_PX / max(h, w))]
    if scales[0] < 1.0:
        scales.append(1.0)  # squares too small at the reduced scale: search the full image
    for scale in scales:
        search = (
            gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        )
        ok, corners = cv2.findChessboardCorners(search, size, flags=flags)
        if not ok:
            continue
        # Pixel centres sit at integer coordinates in both images: x_full = (x + 0.5) / s - 0.5.
        coarse = (corners.reshape(-1, 2).astype(np.float64) + 0.5) / scale - 0.5
        spacing = _min_spacing(coarse, size)
        if spacing < 2 * SUBPIX_WINDOW_MIN_PX + 1:
            return f"chessboard {size[0]}x{size[1]} found but its corners are only {spacing:.1f} px apart"
        half = int(
            np.clip(round(SUBPIX_WINDOW_FRACTION * spacing), SUBPIX_WINDOW_MIN_PX, SUBPIX_WINDOW_MAX_PX)
        )
        refined = cv2.cornerSubPix(
            gray, coarse.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1), _SUBPIX_CRITERIA
        )
        method = f"findChessboardCorners + cornerSubPix (half-window {half} px)"
        return refined.reshape(-1, 2).astype(np.float64), method
    sb_flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    ok, corners = cv2.findChessboardCornersSB(gray, size, flags=sb_flags)
    if ok:
        return corners.reshape(-1, 2).astype(np.float64), "findChessboardCornersSB"
    return (
        f"chessboard with {size[0]}x{size[1]} inner corners not found "
        "(findChessboardCorners and findChessboardCornersSB): is the whole board in view, "
        "and are columns x rows its inner corners?"
    )


def _min_spacing(points: NDArray[np.float64], size: tuple[int, int]) -> float:
    grid = points.reshape(size[1], size[0], 2)
    along = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    across = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    return float(min(along.min(), across.min()))


def _blob_detectors(gray: NDArray[np.uint8], count: int) -> list[tuple[cv2.SimpleBlobDetector | None, str]]:
    """Blob detectors to try in turn: OpenCV's default first, so that its centres are exactly
    those of ``findCirclesGrid``; then one whose area bound fits circles of any size in this
    image (a circle is smaller than its grid cell, and the cells fit in the image); then the
    same for light circles on a dark ground."""
    out: list[tuple[cv2.SimpleBlobDetector | None, str]] = [(None, "")]
    for dark in (True, False):
        params = cv2.SimpleBlobDetector.Params()
        params.filterByColor = True
        params.blobColor = 0 if dark else 255
        params.maxArea = float(max(params.maxArea, gray.size / count))
        out.append((cv2.SimpleBlobDetector.create(params), " (any size)" if dark else " (light circles)"))
    return out


def _find_circles(
    gray: NDArray[np.uint8], size: tuple[int, int], *, asymmetric: bool
) -> tuple[NDArray[np.float64], str] | str:
    kind = "asymmetric" if asymmetric else "symmetric"
    base = cv2.CALIB_CB_ASYMMETRIC_GRID if asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    count = size[0] * size[1]
    for detector, note in _blob_detectors(gray, count):
        for flags in (base, base | cv2.CALIB_CB_CLUSTERING):
            if detector is None:
                ok, centres = cv2.findCirclesGrid(gray, size, flags=flags)
            else:
                ok, centres = cv2.findCirclesGrid(gray, size, flags=flags, blobDetector=detector)
            if ok and centres is not None and len(centres) == count:
                how = "findCirclesGrid" + note + (" (clustering)" if flags & cv2.CALIB_CB_CLUSTERING else "")
                return centres.reshape(-1, 2).astype(np.float64), how
    return (
        f"{kind} circle grid of {size[0]}x{size[1]} not found (findCirclesGrid, dark and light "
        "circles): is the whole grid in view, and are columns x rows its circle centres"
        + (" in OpenCV's (points per row, rows)?" if asymmetric else "?")
    )
