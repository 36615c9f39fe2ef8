"""The stereo bundle adjustment as ``calibrate_stereo`` runs it: from the pairs that the
stereo solve kept and each camera's own solve to the spec's calibration and the report.

The numbers are :mod:`flapscope.vision.calibration_bundle`'s; this module gathers its
images (the pairs, and the views that only one camera used, with the corners each
camera's own solve kept), starts it from ``cv2.stereoCalibrate``'s solution, and turns
its result into a :class:`~flapscope.formats.Calibration` (with the covariance and std)
and a :class:`~flapscope.vision.calibration_report.StereoReport`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, CameraModel, Target
from flapscope.formats.models import ParameterCovariance
from flapscope.vision.calibration_bundle import BundleImage, BundleStart, bundle_adjust, distortion_length
from flapscope.vision.calibration_camera import CameraCalibration, DistortionModel
from flapscope.vision.calibration_report import (
    CalibrationError,
    CameraReport,
    DroppedView,
    PairResidual,
    StereoReport,
    ViewResidual,
)
from flapscope.vision.targets import Detection, TargetPoints


def make_calibration(
    image_size: tuple[int, int],
    left: CameraModel,
    right: CameraModel,
    R: NDArray[np.float64],
    T: NDArray[np.float64],
    rms_px: float,
    covariance: ParameterCovariance | None = None,
) -> Calibration:
    """The spec's calibration of a solved rig (R (3, 3), T (3,) mm), with the std of a
    covariance when there is one."""
    return Calibration(
        image_size=image_size,
        left=left,
        right=right,
        R=tuple(tuple(float(v) for v in row) for row in R),  # type: ignore[arg-type]
        T=(float(T[0]), float(T[1]), float(T[2])),
        rms_px=rms_px,
        covariance=covariance,
        std=None if covariance is None else tuple(covariance.std().items()),
    )


def corner_mask(report: CameraReport, name: str, count: int) -> NDArray[np.bool_]:
    """(count,) bool: the corners of view ``name`` that its camera's own solve kept."""
    mask = np.ones(count, dtype=bool)
    for c in report.corners_dropped:
        if c.view == name:
            mask[c.corner] = False
    return mask


@dataclass(frozen=True)
class StereoStart:
    """The pairs that the stereo solve kept (right points relabelled to agree with the left:
    point k is point right_perm[k] of the detection), the corners each camera kept, the
    left-frame target poses (6,) and R, T that cv2.stereoCalibrate found."""

    names: list[str]
    left: list[TargetPoints]
    right: list[TargetPoints]
    right_perm: list[NDArray[np.intp]]
    left_mask: list[NDArray[np.bool_]]
    right_mask: list[NDArray[np.bool_]]
    poses: list[NDArray[np.float64]]
    R: NDArray[np.float64]
    T: NDArray[np.float64]


def adjust_rig(
    detections: Mapping[str, tuple[Detection, Detection]],
    cams: dict[str, CameraCalibration],
    stereo: StereoStart,
    dropped: list[DroppedView],
    image_size: tuple[int, int],
    target: Target | None,
    *,
    distortion: DistortionModel,
    refine: bool,
    corner_sigma: float | None,
    max_bad_fraction: float,
) -> tuple[Calibration, StereoReport]:
    """The bundle-adjusted calibration and its report, from the stereo solve's start.

    ``detections``: each view's (left, right) detection by name; ``cams`` each camera's
    own solve; ``dropped`` the pairs dropped so far (the adjustment's are appended).
    Raises CalibrationError when the adjustment cannot determine the rig."""
    images: list[BundleImage] = []
    masks: list[NDArray[np.bool_]] = []
    poses: list[NDArray[np.float64]] = []
    for v, name in enumerate(stereo.names):
        lp, rp = stereo.left[v], stereo.right[v]
        images.append(
            BundleImage(name, 0, v, False, lp.object_points, lp.image_points, np.arange(len(lp.image_points)))
        )
        images.append(BundleImage(name, 1, v, True, rp.object_points, rp.image_points, stereo.right_perm[v]))
        masks += [stereo.left_mask[v], stereo.right_mask[v]]
        poses.append(stereo.poses[v])
    # Views that one camera used in its own solve but that are not in the stereo solve.
    in_stereo = set(stereo.names)
    singles: dict[int, str] = {}
    if refine:
        for c, side in enumerate(("left", "right")):
            cam = cams[side]
            for vr in cam.report.views:
                found = detections[vr.name][c]
                if vr.name in in_stereo or not isinstance(found, TargetPoints):
                    continue
                mask = corner_mask(cam.report, vr.name, len(found.image_points))
                ok, r, t = cv2.solvePnP(
                    found.object_points[mask],
                    found.image_points[mask],
                    cam.model.K_array,
                    cam.model.dist_array,
                    flags=cv2.SOLVEPNP_ITERATIVE,
                )
                if not ok:
                    continue
                singles[len(poses)] = side
                images.append(
                    BundleImage(
                        vr.name,
                        c,
                        len(poses),
                        False,
                        found.object_points,
                        found.image_points,
                        np.arange(len(found.image_points)),
                    )
                )
                masks.append(mask)
                poses.append(np.r_[np.ravel(r), np.ravel(t)])
    left, right = cams["left"], cams["right"]
    nd = distortion_length(distortion)
    start = BundleStart(
        (left.model.K_array, right.model.K_array),
        (_dist(left.model.dist_array, nd), _dist(right.model.dist_array, nd)),
        np.asarray(cv2.Rodrigues(stereo.R)[0], np.float64).ravel(),
        stereo.T,
        np.array(poses),
    )
    try:
        result = bundle_adjust(
            images,
            start,
            distortion=distortion,
            refine_intrinsics=refine,
            active=masks,
            corner_sigma=corner_sigma,
            max_bad_fraction=max_bad_fraction,
        )
    except ValueError as exc:
        message = f"stereo bundle adjustment: {exc}"
        report = StereoReport.empty(image_size, target, left.report, right.report)
        raise CalibrationError(message, replace(report, dropped=tuple(dropped), error=message)) from exc
    for view, reason in sorted(result.dropped_views.items()):
        name = images[[im.view for im in images].index(view)].name
        if view in singles:
            reason = f"{singles[view]} image alone (not in the stereo solve): {reason}"
        dropped.append(DroppedView(name, reason))
    left_model = CameraModel.from_arrays(result.K[0], result.dist[0]) if refine else left.model
    right_model = CameraModel.from_arrays(result.K[1], result.dist[1]) if refine else right.model
    covariance = ParameterCovariance(
        result.parameters, tuple(tuple(float(x) for x in row) for row in result.covariance)
    )
    calibration = make_calibration(
        image_size, left_model, right_model, result.R, result.T, result.rms_px, covariance
    )
    sq = [np.sum(r[a] ** 2) for r, a in zip(result.residuals, result.active, strict=True)]
    cnt = [int(a.sum()) for a in result.active]
    pair_rows: list[PairResidual] = []
    single_rows: list[ViewResidual] = []
    for v in range(len(poses)):
        ims = [i for i, im in enumerate(images) if im.view == v and cnt[i] > 0]
        if not ims:
            continue
        if v in singles:
            (i,) = ims
            single_rows.append(
                ViewResidual(f"{singles[v]}: {images[i].name}", float(np.sqrt(sq[i] / cnt[i])), cnt[i])
            )
            continue
        il, ir = ims
        both = float(np.sqrt((sq[il] + sq[ir]) / (cnt[il] + cnt[ir])))
        pair_rows.append(
            PairResidual(
                images[il].name, both, float(np.sqrt(sq[il] / cnt[il])), float(np.sqrt(sq[ir] / cnt[ir]))
            )
        )
    corners = left.report.corners_dropped + right.report.corners_dropped + result.dropped_corners
    report = StereoReport(
        image_size=image_size,
        target=target,
        left=replace(left.report, model=left_model),
        right=replace(right.report, model=right_model),
        stereo_rms_px=result.rms_px,
        baseline=calibration.baseline_mm,
        pairs=tuple(pair_rows),
        dropped=tuple(dropped),
        R=calibration.R,
        T=calibration.T,
        refine_intrinsics=refine,
        method="bundle",
        std=tuple(covariance.std().items()),
        baseline_std=_baseline_std(result.T, covariance),
        sigma_px=result.sigma_px,
        corners_dropped=corners,
        single_views=tuple(single_rows),
        iterations=result.iterations,
    )
    return calibration, report


def _dist(d: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    out = np.zeros(n)
    d = np.asarray(d, dtype=np.float64).ravel()[:n]
    out[: d.size] = d
    return out


def _baseline_std(T: NDArray[np.float64], covariance: ParameterCovariance) -> float:
    """Standard deviation of |T| (the target's unit) from the covariance of T."""
    idx = [covariance.parameters.index(n) for n in ("T.x", "T.y", "T.z")]
    c = covariance.array[np.ix_(idx, idx)]
    u = T / np.linalg.norm(T)
    return float(np.sqrt(max(float(u @ c @ u), 0.0)))
