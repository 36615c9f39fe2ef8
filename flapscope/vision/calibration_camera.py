"""One camera's intrinsics and distortion from its views of a target (Zhang's method).

``cv2.calibrateCamera`` with OpenCV's 5-coefficient distortion model by default. Every
view's RMS reprojection error is kept. A view is dropped, with the reason, when its target
was not found or when it stands out: its RMS is more than ``outlier_factor`` (3) times the
median and more than ``outlier_min_px`` (0.5 px); the worst such view goes first and the
solve is redone, as long as ``min_views`` remain.

A calibration that cannot serve is refused with :class:`CalibrationError`:

- fewer than ``min_views`` usable views (default :data:`MIN_VIEWS` = 6: below that
  Zhang's method with 5 distortion coefficients is barely determined and one bad view
  cannot be told from a good one);
- an RMS reprojection error above ``max_rms_px`` (default :data:`MAX_RMS_PX` = 1.0 px: a
  sharp target found well gives 0.1 to 0.5 px; more than a pixel means a wrong target size,
  a target that is not flat, blur or wrong matches, and markers measured with it would
  carry errors of the same order).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import CameraModel
from flapscope.vision.calibration_report import (
    CalibrationError,
    CameraReport,
    DroppedCorner,
    DroppedView,
    ViewResidual,
)
from flapscope.vision.targets import Detection, TargetMiss, TargetPoints

MIN_VIEWS = 6
MAX_RMS_PX = 1.0
OUTLIER_FACTOR = 3.0
OUTLIER_MIN_PX = 0.5
CORNER_SIGMA = 5.0
MAX_BAD_FRACTION = 0.2
MAD_TO_SIGMA = 1.4826  # a normal distribution's sigma over its median absolute deviation

DistortionModel = Literal["k1k2", "k1k2p1p2", "k1k2p1p2k3", "rational"]
DIST_FLAGS: dict[str, int] = {
    "k1k2": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "k1k2p1p2": cv2.CALIB_FIX_K3,
    "k1k2p1p2k3": 0,
    "rational": cv2.CALIB_RATIONAL_MODEL,
}
"""OpenCV flags of each distortion model: k1 k2 only; k1 k2 p1 p2; OpenCV's default 5
coefficients k1 k2 p1 p2 k3; the rational model's 8."""
CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class View:
    """One image of the target in one camera: its name and what the detector found."""

    name: str
    detection: Detection


@dataclass(frozen=True)
class CameraCalibration:
    """One camera solved: its model, RMS reprojection error (px) and the report."""

    model: CameraModel
    image_size: tuple[int, int]
    rms_px: float
    report: CameraReport


def f32(a: NDArray[np.float64]) -> NDArray[np.float32]:
    """Points as the contiguous float32 arrays OpenCV's calibration takes."""
    return np.ascontiguousarray(a, dtype=np.float32)


def find_outlier(errors: Sequence[float], factor: float, min_px: float) -> tuple[int, float] | None:
    """Index of the view that stands out most (> factor x median and > min_px) and the median."""
    med = float(np.median(errors))
    worst = int(np.argmax(errors))
    if errors[worst] > factor * med and errors[worst] > min_px:
        return worst, med
    return None


def rms_problem(what: str, rms: float, max_rms_px: float) -> str | None:
    """Why an RMS over the bound cannot serve, and what to do; None if within it."""
    if rms <= max_rms_px:
        return None
    return (
        f"{what}: RMS reprojection error {rms:.3f} px is over the bound of {max_rms_px:g} px: check that "
        "the target's columns, rows and pitch match the printed target, that it is flat and sharp "
        "in every image, and take more views; or raise max_rms_px if this accuracy will do"
    )


def too_few(what: str, found: int, min_views: int, dropped: Sequence[DroppedView]) -> str:
    """Why too few views cannot serve, what was dropped, and what to do."""
    reasons = "; ".join(f"{d.name}: {d.reason}" for d in dropped[:5])
    more = f" (and {len(dropped) - 5} more)" if len(dropped) > 5 else ""
    return (
        f"{what}: only {found} usable view(s), at least {min_views} are needed: take more views "
        "with the whole target in the image, tilted in different directions and covering the "
        "field, and check the target's type, columns and rows"
        + (f". Dropped: {reasons}{more}" if dropped else "")
    )


def screen_corners(
    residuals: Sequence[NDArray[np.float64]],
    active: Sequence[NDArray[np.bool_]],
    corner_sigma: float,
    max_bad_fraction: float,
) -> tuple[float, list[NDArray[np.bool_]], list[int]]:
    """The corner of each view whose residual stands out most, against the robust
    residual scale of all views, when it stands out.

    ``residuals``: (K, 2) px per view; ``active``: (K,) bool per view, the corners in use.
    The scale sigma is 1.4826 x the median absolute residual coordinate over the active
    corners (the MAD: a few bad corners cannot inflate it); a corner stands out when its
    2-D residual is over ``corner_sigma`` sigmas (5 sigma: a good corner does so with
    probability exp(-12.5) = 4e-6). Only the worst corners of a view are named at a time,
    those over the bound and within a factor 2 of the view's worst: one bad corner drags
    the view's fit, and with it its neighbours' residuals (a corner 5 px off pushes its
    neighbours past 5 sigma of a 0.03 px detector), so the caller drops them, solves again
    and asks again. Returns sigma (px), for each view the corners to drop ((K,) bool, all
    False where none), and the views that would then have lost more than
    ``max_bad_fraction`` of their corners (bad views rather than bad corners; no corner
    is named there).
    """
    coords = [r[a].ravel() for r, a in zip(residuals, active, strict=True) if a.any()]
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(np.concatenate(coords)))) if coords else 0.0
    drop: list[NDArray[np.bool_]] = []
    bad_views: list[int] = []
    for i, (r, a) in enumerate(zip(residuals, active, strict=True)):
        norm = np.where(a, np.hypot(r[:, 0], r[:, 1]), 0.0)
        worst = float(norm.max()) if len(a) else 0.0
        bad = (norm > corner_sigma * sigma) & (norm >= 0.5 * worst) if sigma > 0 else np.zeros(len(a), bool)
        if bad.any() and int((~a).sum()) + int(bad.sum()) > max_bad_fraction * len(a):
            bad_views.append(i)
            bad = np.zeros(len(a), dtype=bool)
        drop.append(bad)
    return sigma, drop, bad_views


@dataclass(frozen=True)
class _Solved:
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    rms_px: float
    used: list[int]
    per_view_px: list[float]
    outliers: list[DroppedView]
    corners: list[DroppedCorner]


def _solve_camera(
    points: list[TargetPoints],
    names: list[str],
    image_size: tuple[int, int],
    *,
    flags: int,
    min_views: int,
    outlier_factor: float,
    outlier_min_px: float,
    label: str,
    camera: str,
    corner_sigma: float | None,
    max_bad_fraction: float,
) -> _Solved | None:
    """Calibrate from the given views, dropping standout corners (when ``corner_sigma`` is
    set) and then standout views one by one; None if too few views."""
    active = list(range(len(points)))
    masks = [np.ones(len(p.image_points), dtype=bool) for p in points]
    outliers: list[DroppedView] = []
    corners: list[DroppedCorner] = []
    while len(active) >= min_views:
        obj = [f32(points[i].object_points[masks[i]]) for i in active]
        img = [f32(points[i].image_points[masks[i]]) for i in active]
        try:
            rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
                obj,
                img,
                image_size,
                np.zeros((3, 3)),
                np.zeros((1, 8 if flags & cv2.CALIB_RATIONAL_MODEL else 5)),
                flags=flags,
                criteria=CRITERIA,
            )
        except cv2.error as exc:
            raise CalibrationError(
                f"{label}: OpenCV cannot solve these {len(active)} views ({exc.msg.strip()}): "
                "take views with the target tilted in different directions, not all face-on"
            ) from exc
        if corner_sigma is not None:
            residuals = []
            for i, r, t in zip(active, rvecs, tvecs, strict=True):
                proj = cv2.projectPoints(points[i].object_points, r, t, K, dist)[0].reshape(-1, 2)
                residuals.append(proj - points[i].image_points)
            sigma, drop, _ = screen_corners(
                residuals, [masks[i] for i in active], corner_sigma, max_bad_fraction
            )
            for i, r, bad in zip(active, residuals, drop, strict=True):
                for k in np.flatnonzero(bad):
                    e = float(np.hypot(*r[k]))
                    corners.append(DroppedCorner(names[i], camera, int(k), e, e / sigma, label))
                masks[i] &= ~bad
            if any(bad.any() for bad in drop):
                continue
        errors = [float(e) for e in np.asarray(per_view).ravel()]
        standout = find_outlier(errors, outlier_factor, outlier_min_px) if len(active) > min_views else None
        if standout is None:
            return _Solved(
                np.asarray(K, dtype=np.float64),
                np.asarray(dist, dtype=np.float64).ravel(),
                float(rms),
                active,
                errors,
                outliers,
                [c for c in corners if any(names[i] == c.view for i in active)],
            )
        worst, med = standout
        outliers.append(
            DroppedView(
                names[active[worst]],
                f"view stands out: RMS {errors[worst]:.3f} px > {outlier_factor:g} x the median "
                f"{med:.3f} px and > {outlier_min_px:g} px (blur, a moving or bent target, wrong corners)",
            )
        )
        del active[worst]
    return None


def calibrate_camera(
    views: Sequence[View],
    image_size: tuple[int, int],
    *,
    camera: str = "camera",
    distortion: DistortionModel = "k1k2p1p2k3",
    min_views: int = MIN_VIEWS,
    max_rms_px: float = MAX_RMS_PX,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_min_px: float = OUTLIER_MIN_PX,
    corner_sigma: float | None = None,
    max_bad_fraction: float = MAX_BAD_FRACTION,
) -> CameraCalibration:
    """One camera's intrinsics and distortion from its views of a target.

    ``image_size`` is (width, height) px. Views whose target was not found are dropped with
    the detector's reason. With ``corner_sigma`` (e.g. :data:`CORNER_SIGMA` = 5), corners
    whose residual is over that many robust sigmas are dropped (reported in
    ``report.corners_dropped``) and the solve redone before standout views are looked
    for (:func:`screen_corners`); None (the default) keeps every corner, as OpenCV does.
    Raises CalibrationError when too few views remain or the RMS reprojection error is
    over ``max_rms_px``.
    """
    min_views = max(int(min_views), 3)
    label = f"{camera} camera" if camera in ("left", "right") else camera
    dropped = [DroppedView(v.name, v.detection.reason) for v in views if isinstance(v.detection, TargetMiss)]
    found = [v for v in views if isinstance(v.detection, TargetPoints)]
    points = [v.detection for v in found if isinstance(v.detection, TargetPoints)]
    names = [v.name for v in found]
    solved = _solve_camera(
        points,
        names,
        image_size,
        flags=DIST_FLAGS[distortion],
        min_views=min_views,
        outlier_factor=outlier_factor,
        outlier_min_px=outlier_min_px,
        label=label,
        camera=camera,
        corner_sigma=corner_sigma,
        max_bad_fraction=max_bad_fraction,
    )
    if solved is None:
        message = too_few(label, len(points), min_views, dropped)
        report = CameraReport(camera, image_size, None, (), tuple(dropped), None, error=message)
        raise CalibrationError(message, report)
    model = CameraModel.from_arrays(solved.K, solved.dist)
    report = CameraReport(
        camera,
        image_size,
        solved.rms_px,
        tuple(
            ViewResidual(names[i], e, len(points[i].image_points))
            for i, e in zip(solved.used, solved.per_view_px, strict=True)
        ),
        tuple(dropped + solved.outliers),
        model,
        corners_dropped=tuple(solved.corners),
    )
    problem = rms_problem(label, solved.rms_px, max_rms_px)
    if problem is not None:
        raise CalibrationError(problem, replace(report, error=problem))
    return CameraCalibration(model, image_size, solved.rms_px, report)
