"""Stereo and single-camera calibration from images of a target (METHOD.md step 1).

Each camera is calibrated on its own (:mod:`flapscope.vision.calibration_camera`:
``cv2.calibrateCamera``, OpenCV's 5-coefficient model by default, standout views dropped),
then the pair with ``cv2.stereoCalibrate``, those intrinsics fixed. A pair is used for the
stereo solve when both its images gave a usable view; pairs that stand out in the stereo
solve (RMS > 3 x median and > 0.5 px) are dropped one by one like views. Everything
dropped says why.

By default (``method="bundle"``) that solution is only the start of a stereo bundle
adjustment (:mod:`flapscope.vision.calibration_bundle`, docs/calibration.md) that refines
both cameras' intrinsics and distortion, R, T and every view's pose together, with the
images that only one camera could use; single corners whose residual stands out (over 5
robust sigmas) are dropped and named in the report, in each camera's own solve and in the
adjustment. The solved :class:`~flapscope.formats.Calibration` then carries the
covariance and standard deviations of its rig parameters. ``method="opencv"`` stops at
``cv2.stereoCalibrate`` (intrinsics fixed, or refined there with ``refine_intrinsics``).

Refused with :class:`CalibrationError` (message: what to do; ``report``: what was seen):
fewer than ``min_views`` (default 6) usable views per camera or pairs for the stereo
solve, or an RMS (per camera or stereo) over ``max_rms_px`` (default 1.0 px); the reasons
for these bounds are in :mod:`flapscope.vision.calibration_camera`.

This is the public face of calibration: it re-exports the single-camera API. The
functions take arrays and return dataclasses; the entry points that start from images
(:func:`calibrate_stereo_images`, :func:`calibrate_camera_images`) read them only through
``flapscope.formats``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Bundle, Calibration, CalibrationImages, CameraModel, Target
from flapscope.formats.images import Image, ImageError, read_image
from flapscope.vision.calibration_bundle import rig_parameter_names
from flapscope.vision.calibration_camera import (
    CORNER_SIGMA,
    CRITERIA,
    DIST_FLAGS,
    MAX_BAD_FRACTION,
    MAX_RMS_PX,
    MIN_VIEWS,
    OUTLIER_FACTOR,
    OUTLIER_MIN_PX,
    CameraCalibration,
    DistortionModel,
    View,
    calibrate_camera,
    f32,
    find_outlier,
    rms_problem,
    too_few,
)
from flapscope.vision.calibration_report import (
    CalibrationError,
    CameraReport,
    DroppedCorner,
    DroppedView,
    PairResidual,
    StereoReport,
    ViewResidual,
)
from flapscope.vision.calibration_stereo import StereoStart, adjust_rig, corner_mask, make_calibration
from flapscope.vision.targets import (
    Detection,
    Refine,
    TargetMiss,
    TargetPoints,
    find_target,
    symmetric_orders,
)

Method = Literal["bundle", "opencv"]
"""How the stereo rig is solved: ``bundle``, a stereo bundle adjustment of everything
together, with corner outliers dropped and the covariance; ``opencv``,
``cv2.stereoCalibrate`` after each camera's own ``cv2.calibrateCamera``."""

__all__ = [
    "CORNER_SIGMA",
    "MAX_BAD_FRACTION",
    "MAX_RMS_PX",
    "MIN_VIEWS",
    "OUTLIER_FACTOR",
    "OUTLIER_MIN_PX",
    "CalibrationError",
    "CameraCalibration",
    "CameraReport",
    "DistortionModel",
    "DroppedCorner",
    "DroppedView",
    "Method",
    "PairResidual",
    "PairView",
    "StereoCalibration",
    "StereoReport",
    "View",
    "ViewResidual",
    "calibrate_camera",
    "calibrate_camera_images",
    "calibrate_stereo",
    "calibrate_stereo_images",
    "detect_view",
    "rig_parameter_names",
]


@dataclass(frozen=True)
class PairView:
    """One stereo pair of the target: its name and what was found in each image."""

    name: str
    left: Detection
    right: Detection


@dataclass(frozen=True)
class StereoCalibration:
    """A stereo rig solved: the spec's calibration (``rms_px`` = stereo RMS) and the report."""

    calibration: Calibration
    report: StereoReport


def _relative_translation(
    r_left: NDArray[np.float64],
    t_left: NDArray[np.float64],
    r_right: NDArray[np.float64],
    t_right: NDArray[np.float64],
) -> NDArray[np.float64]:
    """T of X_right = R X_left + T from the target's pose in each camera."""
    R_l, _ = cv2.Rodrigues(r_left)
    R_r, _ = cv2.Rodrigues(r_right)
    R = R_r @ R_l.T
    return np.asarray(t_right - R @ t_left, dtype=np.float64)


def _reconcile_orders(
    left: list[TargetPoints],
    right: list[TargetPoints],
    left_poses: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
    K_right: NDArray[np.float64],
    dist_right: NDArray[np.float64],
) -> list[tuple[TargetPoints, NDArray[np.intp]]]:
    """Right views relabelled, where the target's symmetry allows, to agree with the left,
    each with its permutation (relabelled point k is point perm[k] of the detection).

    A symmetric target (a square grid, a chessboard up to 180 deg) can be labelled
    differently in the two images of a pair; the labelling that puts the right camera where
    the other pairs put it (the median stereo translation) is the one that matches.
    """
    Option = tuple[TargetPoints, NDArray[np.intp], NDArray[np.float64]]
    options: list[list[Option]] = []
    for lp, rp, (rl, tl) in zip(left, right, left_poses, strict=True):
        row: list[Option] = []
        for perm in symmetric_orders(rp.object_points, *rp.grid):
            relabelled = replace(rp, image_points=rp.image_points[perm])
            ok, rr, tr = cv2.solvePnP(
                lp.object_points, relabelled.image_points, K_right, dist_right, flags=cv2.SOLVEPNP_ITERATIVE
            )
            if ok:
                t = _relative_translation(
                    rl, tl, np.asarray(rr, np.float64).ravel(), np.asarray(tr, np.float64).ravel()
                )
                row.append((relabelled, perm, t))
        identity = np.arange(len(rp.image_points), dtype=np.intp)
        options.append(row or [(rp, identity, np.full(3, np.inf))])
    median_t = np.median(np.array([row[0][2] for row in options]), axis=0)
    best = [min(row, key=lambda o: float(np.linalg.norm(o[2] - median_t))) for row in options]
    return [(o[0], o[1]) for o in best]


def calibrate_stereo(
    pairs: Sequence[PairView],
    image_size: tuple[int, int],
    *,
    method: Method = "bundle",
    distortion: DistortionModel = "k1k2p1p2k3",
    refine_intrinsics: bool | None = None,
    min_views: int = MIN_VIEWS,
    max_rms_px: float = MAX_RMS_PX,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_min_px: float = OUTLIER_MIN_PX,
    corner_sigma: float | None = CORNER_SIGMA,
    max_bad_fraction: float = MAX_BAD_FRACTION,
    target: Target | None = None,
) -> StereoCalibration:
    """The stereo calibration (X_right = R X_left + T, T in the target's unit, mm) of a rig.

    Each camera is calibrated from every view in which it found the target; the stereo
    solve starts from the pairs found in both images and not dropped from either camera.
    ``image_size`` is (width, height) px.

    ``method="bundle"`` (the default): a stereo bundle adjustment
    (:mod:`flapscope.vision.calibration_bundle`) refines both cameras' intrinsics and
    distortion, R, T and every view's pose together, the views that only one camera
    could use included; corners whose residual is over ``corner_sigma`` robust sigmas
    (None: keep all) are dropped, in each camera's own solve and in the adjustment, and
    a view with more than ``max_bad_fraction`` of its corners so is dropped whole. The
    calibration carries the covariance and standard deviations of the rig parameters.
    ``refine_intrinsics=False`` fixes each camera's own intrinsics (R, T and the poses
    only, and their covariance given those intrinsics).

    ``method="opencv"``: ``cv2.stereoCalibrate`` with each camera's intrinsics fixed
    (``refine_intrinsics`` None or False) or as a starting guess (True); every corner
    kept, no covariance.

    Raises CalibrationError, with the report so far, for too few views or pairs and for
    an RMS over ``max_rms_px``.
    """
    if method not in ("bundle", "opencv"):
        raise ValueError(f"method must be 'bundle' or 'opencv', not {method!r}")
    refine = (method == "bundle") if refine_intrinsics is None else bool(refine_intrinsics)
    screen = corner_sigma if method == "bundle" else None
    options = {
        "distortion": distortion,
        "min_views": min_views,
        "max_rms_px": max_rms_px,
        "outlier_factor": outlier_factor,
        "outlier_min_px": outlier_min_px,
        "corner_sigma": screen,
        "max_bad_fraction": max_bad_fraction,
    }
    if len({p.name for p in pairs}) != len(pairs):
        raise ValueError("pair names must be unique")
    cams: dict[str, CameraCalibration] = {}
    for side in ("left", "right"):
        views = [View(p.name, getattr(p, side)) for p in pairs]
        try:
            cams[side] = calibrate_camera(views, image_size, camera=side, **options)  # type: ignore[arg-type]
        except CalibrationError as exc:
            failed = exc.report if isinstance(exc.report, CameraReport) else None
            done = cams["left"].report if "left" in cams else None
            partial = StereoReport.empty(image_size, target, *((done, failed) if done else (failed, None)))
            raise CalibrationError(str(exc), replace(partial, error=str(exc))) from exc
    left, right = cams["left"], cams["right"]

    usable = {v.name for v in left.report.views} & {v.name for v in right.report.views}
    dropped: list[DroppedView] = []
    for p in pairs:
        if p.name not in usable:
            why = [
                f"{r.camera} image: {d.reason}"
                for r in (left.report, right.report)
                for d in r.dropped
                if d.name == p.name
            ]
            dropped.append(DroppedView(p.name, "; ".join(why) or "not usable in both cameras"))
    chosen = [p for p in pairs if p.name in usable]
    lpts = [p.left for p in chosen if isinstance(p.left, TargetPoints)]
    rpts = [p.right for p in chosen if isinstance(p.right, TargetPoints)]
    names = [p.name for p in chosen]
    min_pairs = max(int(min_views), 3)

    def refuse(message: str, stereo_dropped: Sequence[DroppedView]) -> CalibrationError:
        report = StereoReport.empty(image_size, target, left.report, right.report)
        return CalibrationError(message, replace(report, dropped=tuple(stereo_dropped), error=message))

    if len(chosen) < min_pairs:
        raise refuse(too_few("stereo", len(chosen), min_pairs, dropped), dropped)

    K1, d1 = left.model.K_array, left.model.dist_array
    K2, d2 = right.model.K_array, right.model.dist_array
    reconciled = _reconcile_orders(lpts, rpts, _left_poses(lpts, K1, d1), K2, d2)
    rpts = [r for r, _ in reconciled]
    rperm = [perm for _, perm in reconciled]
    lmask = [corner_mask(left.report, n, len(p.image_points)) for n, p in zip(names, lpts, strict=True)]
    rmask = [
        corner_mask(right.report, n, len(p.image_points))[perm]
        for n, p, perm in zip(names, rpts, rperm, strict=True)
    ]
    both = [a & b for a, b in zip(lmask, rmask, strict=True)]
    flags = DIST_FLAGS[distortion] | (
        cv2.CALIB_USE_INTRINSIC_GUESS if refine and method == "opencv" else cv2.CALIB_FIX_INTRINSIC
    )
    active = list(range(len(chosen)))
    while True:
        try:
            rms, K1s, d1s, K2s, d2s, R, T, _, _, rvecs, tvecs, per_view = cv2.stereoCalibrateExtended(
                [f32(lpts[i].object_points[both[i]]) for i in active],
                [f32(lpts[i].image_points[both[i]]) for i in active],
                [f32(rpts[i].image_points[both[i]]) for i in active],
                K1.copy(),
                d1.copy(),
                K2.copy(),
                d2.copy(),
                image_size,
                np.eye(3),
                np.zeros((3, 1)),
                flags=flags,
                criteria=CRITERIA,
            )
        except cv2.error as exc:
            raise refuse(
                f"stereo: OpenCV cannot solve these {len(active)} pairs ({exc.msg.strip()}): "
                "take pairs with the target tilted in different directions",
                dropped,
            ) from exc
        pv = np.asarray(per_view, dtype=np.float64).reshape(-1, 2)
        pair_rms = [float(np.sqrt((a * a + b * b) / 2.0)) for a, b in pv]
        standout = find_outlier(pair_rms, outlier_factor, outlier_min_px) if len(active) > min_pairs else None
        if standout is None:
            break
        k, med = standout
        dropped.append(
            DroppedView(
                names[active[k]],
                f"stereo pair stands out: RMS {pair_rms[k]:.3f} px > {outlier_factor:g} x the median "
                f"{med:.3f} px and > {outlier_min_px:g} px (the target moved between the two "
                "exposures, or the two images label its points differently)",
            )
        )
        del active[k]

    R_rows = np.asarray(R, dtype=np.float64).reshape(3, 3)
    T_vec = np.asarray(T, dtype=np.float64).ravel()
    if method == "opencv":
        left_model, right_model = left.model, right.model
        if refine:
            left_model = CameraModel.from_arrays(np.asarray(K1s, np.float64), np.asarray(d1s, np.float64))
            right_model = CameraModel.from_arrays(np.asarray(K2s, np.float64), np.asarray(d2s, np.float64))
        calibration = make_calibration(image_size, left_model, right_model, R_rows, T_vec, float(rms))
        report = StereoReport(
            image_size=image_size,
            target=target,
            left=replace(left.report, model=left_model) if refine else left.report,
            right=replace(right.report, model=right_model) if refine else right.report,
            stereo_rms_px=float(rms),
            baseline=calibration.baseline_mm,
            pairs=tuple(
                PairResidual(names[i], pair_rms[j], float(pv[j, 0]), float(pv[j, 1]))
                for j, i in enumerate(active)
            ),
            dropped=tuple(dropped),
            R=calibration.R,
            T=calibration.T,
            refine_intrinsics=refine,
            method="opencv",
        )
    else:
        stereo = StereoStart(
            names=[names[i] for i in active],
            left=[lpts[i] for i in active],
            right=[rpts[i] for i in active],
            right_perm=[rperm[i] for i in active],
            left_mask=[lmask[i] for i in active],
            right_mask=[rmask[i] for i in active],
            poses=[np.r_[np.ravel(r), np.ravel(t)] for r, t in zip(rvecs, tvecs, strict=True)],
            R=R_rows,
            T=T_vec,
        )
        calibration, report = adjust_rig(
            {p.name: (p.left, p.right) for p in pairs},
            cams,
            stereo,
            dropped,
            image_size,
            target,
            distortion=distortion,
            refine=refine,
            corner_sigma=screen,
            max_bad_fraction=max_bad_fraction,
        )
        if len(report.pairs) < min_pairs:
            raise refuse(too_few("stereo", len(report.pairs), min_pairs, report.dropped), report.dropped)
    problem = rms_problem("stereo", float(report.stereo_rms_px or 0.0), max_rms_px)
    if problem is not None:
        raise CalibrationError(problem, replace(report, error=problem))
    return StereoCalibration(calibration, report)


def _left_poses(
    points: list[TargetPoints], K: NDArray[np.float64], dist: NDArray[np.float64]
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    out: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    for p in points:
        ok, r, t = cv2.solvePnP(p.object_points, p.image_points, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if ok:
            out.append((np.asarray(r, np.float64).ravel(), np.asarray(t, np.float64).ravel()))
        else:
            out.append((np.zeros(3), np.full(3, np.inf)))
    return out


def detect_view(
    name: str, image: Image, target: Target, image_size: tuple[int, int], *, refine: Refine | None = None
) -> View:
    """The view of ``target`` in ``image``; a size other than ``image_size`` (w, h) is a miss."""
    h, w = image.shape[:2]
    if (w, h) != tuple(image_size):
        return View(
            name, TargetMiss(f"image is {w}x{h} px, the calibration is for {image_size[0]}x{image_size[1]}")
        )
    return View(name, find_target(image, target, refine=refine))


def calibrate_stereo_images(
    images: CalibrationImages,
    bundle: Bundle,
    *,
    refine: Refine | None = None,
    unreadable: Literal["drop", "raise"] = "drop",
    progress: Callable[[int, int], None] | None = None,
    method: Method = "bundle",
    distortion: DistortionModel = "k1k2p1p2k3",
    refine_intrinsics: bool | None = None,
    min_views: int = MIN_VIEWS,
    max_rms_px: float = MAX_RMS_PX,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_min_px: float = OUTLIER_MIN_PX,
    corner_sigma: float | None = CORNER_SIGMA,
    max_bad_fraction: float = MAX_BAD_FRACTION,
) -> StereoCalibration:
    """The stereo calibration of a calibration-images file whose images ``bundle`` holds.

    Paths in ``images`` are relative to ``bundle`` (the folder of the file). An image that
    is missing or cannot be decoded drops its pair, with the reason (``unreadable="drop"``),
    or raises ImageError (``"raise"``). ``progress(done, total)`` is called after each pair.
    The solve and its options are :func:`calibrate_stereo`'s.
    """
    pairs: list[PairView] = []
    total = len(images.pairs)
    for n, p in enumerate(images.pairs):
        sides: list[Detection] = []
        for path in (p.left, p.right):
            try:
                image = read_image(bundle, path)
            except ImageError as exc:
                if unreadable == "raise":
                    raise
                sides.append(TargetMiss(f"unreadable: {exc}"))
                continue
            sides.append(detect_view(path, image, images.target, images.image_size, refine=refine).detection)
        pairs.append(PairView(f"{p.left} | {p.right}", sides[0], sides[1]))
        if progress is not None:
            progress(n + 1, total)
    return calibrate_stereo(
        pairs,
        images.image_size,
        method=method,
        distortion=distortion,
        refine_intrinsics=refine_intrinsics,
        min_views=min_views,
        max_rms_px=max_rms_px,
        outlier_factor=outlier_factor,
        outlier_min_px=outlier_min_px,
        corner_sigma=corner_sigma,
        max_bad_fraction=max_bad_fraction,
        target=images.target,
    )


def calibrate_camera_images(
    images: Sequence[tuple[str, Image]],
    target: Target,
    *,
    image_size: tuple[int, int] | None = None,
    refine: Refine | None = None,
    progress: Callable[[int, int], None] | None = None,
    camera: str = "camera",
    distortion: DistortionModel = "k1k2p1p2k3",
    min_views: int = MIN_VIEWS,
    max_rms_px: float = MAX_RMS_PX,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_min_px: float = OUTLIER_MIN_PX,
) -> CameraCalibration:
    """One camera calibrated from named images of ``target`` (a single-lens check).

    ``image_size`` (width, height) px defaults to the first image's; an image of another
    size is dropped with the reason. ``progress(done, total)`` is called after each image.
    """
    if not images:
        raise CalibrationError(too_few(camera, 0, max(min_views, 3), []))
    if image_size is None:
        h, w = images[0][1].shape[:2]
        image_size = (int(w), int(h))
    views: list[View] = []
    for n, (name, image) in enumerate(images):
        views.append(detect_view(name, image, target, image_size, refine=refine))
        if progress is not None:
            progress(n + 1, len(images))
    return calibrate_camera(
        views,
        image_size,
        camera=camera,
        distortion=distortion,
        min_views=min_views,
        max_rms_px=max_rms_px,
        outlier_factor=outlier_factor,
        outlier_min_px=outlier_min_px,
    )
