"""One stereo frame to 3D marker points: detection, matching, triangulation.

``StereoRig.from_calibration(calibration)`` is built once per calibration (rectification,
cameras); :func:`measure_pair` runs per frame and returns a :class:`FrameMeasurement`
holding the matched points ordered along the blade line (which end is the hub is not
known here: :mod:`flapscope.vision.ids` decides from the shaft axis). A frame without a
usable marker pair raises :class:`FrameError` with the reason.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration
from flapscope.vision.bias import correct_bias
from flapscope.vision.blade_lines import BladeSplit, match_blades
from flapscope.vision.calibration_uncertainty import calibration_point_covariance
from flapscope.vision.disks import Camera
from flapscope.vision.markers import Detections, DetectOptions, Image, detect_markers_many
from flapscope.vision.stereo import MatchOptions, Rectification, match_markers
from flapscope.vision.triangulate import reprojection_residuals, triangulate_points, triangulate_q

FloatArray = NDArray[np.float64]


class FrameError(ValueError):
    """A frame that gives no usable points; ``reason`` is a short code, the message says more."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class MeasureOptions:
    """Per-frame settings. ``prior`` describes, for messages, where the detection and
    matching windows came from (:class:`flapscope.vision.scene.ScenePrior`); ``wide_match``,
    matching by the epipolar constraint alone, tells a frame that the depth window refused
    from one with no stereo pair at all."""

    detect: DetectOptions = field(default_factory=DetectOptions)
    match: MatchOptions = field(default_factory=MatchOptions)
    triangulation: Literal["points", "q"] = "points"
    min_points: int = 1
    max_residual_px: float = 1.0  # a pair reprojecting worse than this is dropped
    wide_match: MatchOptions | None = None
    prior: str = ""
    # Several marked blades: group each image's markers by blade line and match line to
    # line (flapscope.vision.blade_lines); None matches one blade's line, as ever.
    blades: BladeSplit | None = None

    @classmethod
    def for_marker_size(cls, diameter_px: float, **changes: Any) -> MeasureOptions:
        """Options for markers about ``diameter_px`` across in the images (see :func:`expected_marker_px`)."""
        return replace(cls(detect=DetectOptions.for_marker_size(diameter_px)), **changes)


def expected_marker_px(calibration: Calibration, diameter_mm: float, depth_mm: float) -> float:
    """The image diameter (px) of a marker of ``diameter_mm`` facing the left camera at ``depth_mm``."""
    return float(calibration.left.K[0][0] * diameter_mm / depth_mm)


@dataclass(frozen=True)
class StereoRig:
    """What every frame of one calibration shares: the calibration, its rectification, both cameras."""

    calibration: Calibration
    rectification: Rectification
    left: Camera
    right: Camera

    @classmethod
    def from_calibration(cls, calibration: Calibration) -> StereoRig:
        rect = Rectification.from_calibration(calibration)
        left = Camera(calibration.left.K_array, calibration.left.dist_array, np.eye(3), np.zeros(3))
        right = Camera(
            calibration.right.K_array, calibration.right.dist_array, calibration.R_array, calibration.T_array
        )
        return cls(calibration, rect, left, right)


@dataclass(frozen=True)
class FrameMeasurement:
    """Matched markers of one frame, ordered along the blade line (N of them).

    uv_left, uv_right (N, 2) px distorted image centres (x, y); xyz_rig_mm (N, 3) rig frame;
    residual_px (N,) reprojection RMS; cov_mm2 (N, 3, 3) mm^2 from the centres' noise (random,
    independent between frames); sigma_px (N, 2) standard errors of the left and right
    centres; rejected: refusals by reason (detection and matching); cov_calib_mm2 (N, 3, 3)
    mm^2 from the calibration's parameter covariance, when the calibration has one: the
    same error in every frame (systematic), never to be averaged down over frames.
    group (N,) int64: with several marked blades, the blade line each point was matched on
    (0, 1, ...: stage 2 tells which blade it is); None for a frame matched as one blade.
    """

    uv_left: FloatArray
    uv_right: FloatArray
    xyz_rig_mm: FloatArray
    residual_px: FloatArray
    cov_mm2: FloatArray
    sigma_px: FloatArray
    rejected: dict[str, int]
    cov_calib_mm2: FloatArray | None = None
    group: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return int(self.xyz_rig_mm.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict (lists of floats, ints); :meth:`from_dict` reads it back exactly."""
        return {
            "uv_left": self.uv_left.tolist(),
            "uv_right": self.uv_right.tolist(),
            "xyz_rig_mm": self.xyz_rig_mm.tolist(),
            "residual_px": self.residual_px.tolist(),
            "cov_mm2": self.cov_mm2.tolist(),
            "sigma_px": self.sigma_px.tolist(),
            "rejected": {str(k): int(v) for k, v in self.rejected.items()},
            "cov_calib_mm2": None if self.cov_calib_mm2 is None else self.cov_calib_mm2.tolist(),
            # Only a frame of several blades has groups (a one-blade frame's JSON is as it was).
            **({} if self.group is None else {"group": [int(g) for g in self.group]}),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FrameMeasurement:
        def arr(key: str, shape: tuple[int, ...]) -> FloatArray:
            return np.asarray(data[key], dtype=np.float64).reshape(shape)

        n = len(data["xyz_rig_mm"])
        return cls(
            uv_left=arr("uv_left", (n, 2)),
            uv_right=arr("uv_right", (n, 2)),
            xyz_rig_mm=arr("xyz_rig_mm", (n, 3)),
            residual_px=arr("residual_px", (n,)),
            cov_mm2=arr("cov_mm2", (n, 3, 3)),
            sigma_px=arr("sigma_px", (n, 2)),
            rejected={str(k): int(v) for k, v in dict(data.get("rejected", {})).items()},
            cov_calib_mm2=None if data.get("cov_calib_mm2") is None else arr("cov_calib_mm2", (n, 3, 3)),
            group=None if data.get("group") is None else np.asarray(data["group"], dtype=np.int64).reshape(n),
        )


def triangulate_pairs(
    uv_left: FloatArray,
    uv_right: FloatArray,
    sigma_px: FloatArray,
    rig: StereoRig,
    method: Literal["points", "q"],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """xyz (N, 3) mm, residual (N,) px and covariance (N, 3, 3) of matched centres by ``method``."""
    if method == "q":
        rect = rig.rectification
        rl = rect.rectify_left(uv_left)
        rr = rect.rectify_right(uv_right)
        xyz, cov = triangulate_q(rl, rr, rect.Q, rect.R1, sigma_px=sigma_px, axis=rect.axis)
        return xyz, reprojection_residuals(xyz, uv_left, uv_right, rig.calibration), cov
    tri = triangulate_points(uv_left, uv_right, rig.calibration, sigma_px=sigma_px)
    return tri.xyz, tri.residual_px, tri.cov_mm2


def measure_detections(
    left: Detections, right: Detections, rig: StereoRig, *, options: MeasureOptions | None = None
) -> FrameMeasurement:
    """Match and triangulate the detections of one frame; see :func:`measure_pair`."""
    opts = options or MeasureOptions()
    rejected: Counter[str] = Counter()
    for side, det in (("left", left), ("right", right)):
        for k, v in det.rejected.items():
            rejected[f"{side}:{k}"] += v
    prior = f"; expected {opts.prior}" if opts.prior else ""
    if len(left) == 0 or len(right) == 0:
        side = "left" if len(left) == 0 else "right"
        raise FrameError(
            "no_markers", f"no marker found in the {side} image (refused: {dict(rejected)}){prior}"
        )
    rect = rig.rectification
    el = rect.epipolar_left(left.centres)
    er = rect.epipolar_right(right.centres)
    m_left, m_right, group, why = _match(el, er, left, right, rig, opts.match, opts.blades)
    for k, v in why.items():
        rejected[f"match:{k}"] += v
    if m_left.size < opts.min_points:
        raise _no_pairs(left, right, el, er, rig, opts, dict(rejected))
    uv_l = left.centres[m_left]
    uv_r = right.centres[m_right]
    sig = np.stack([left.sigma_px[m_left], right.sigma_px[m_right]], axis=1)
    xyz, res, cov = triangulate_pairs(uv_l, uv_r, sig, rig, opts.triangulation)
    good = (res <= opts.max_residual_px) & (xyz[:, 2] > 0)
    if not good.all():
        rejected["triangulation:residual"] += int((~good).sum())
    if good.sum() < opts.min_points:
        raise FrameError("bad_reprojection", f"no marker pair reprojects within {opts.max_residual_px} px")
    cov_calib = None
    if rig.calibration.covariance is not None:
        cov_calib = calibration_point_covariance(
            uv_l[good], uv_r[good], rig.calibration, xyz=xyz[good], sigma_px=sig[good]
        )
    return FrameMeasurement(
        uv_l[good],
        uv_r[good],
        xyz[good],
        res[good],
        cov[good],
        sig[good],
        {k: v for k, v in rejected.items() if v},
        cov_calib,
        None if group is None else group[good],
    )


def _match(
    el: FloatArray,
    er: FloatArray,
    left: Detections,
    right: Detections,
    rig: StereoRig,
    options: MatchOptions,
    split: BladeSplit | None,
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.int64] | None, dict[str, int]]:
    """(left indices, right indices, groups or None, refusals) of one frame's pairs."""
    camera = rig.rectification.epipolar_camera
    if split is None:
        m = match_markers(
            el, er, sigma_left=left.sigma_px, sigma_right=right.sigma_px, options=options, camera=camera
        )
        return m.left, m.right, None, m.rejected
    b = match_blades(
        el,
        er,
        scale_left=left.axes[:, 0] / split.diameter_mm,
        scale_right=right.axes[:, 0] / split.diameter_mm,
        split=split,
        sigma_left=left.sigma_px,
        sigma_right=right.sigma_px,
        options=options,
        camera=camera,
    )
    return b.left, b.right, b.group, b.rejected


def _no_pairs(
    left: Detections,
    right: Detections,
    el: FloatArray,
    er: FloatArray,
    rig: StereoRig,
    opts: MeasureOptions,
    rejected: dict[str, int],
) -> FrameError:
    """The error of a frame without pairs: whether pairs exist that only the depth window refused."""
    if opts.wide_match is not None:
        w_left, w_right, _, _ = _match(el, er, left, right, rig, opts.wide_match, opts.blades)
        if w_left.size:
            z = rig.rectification.depth_mm(el[w_left, 0] - er[w_right, 0])
            return FrameError(
                "outside_depth_prior",
                f"{w_left.size} marker pair(s) fit the epipolar geometry at depths "
                f"{float(z.min()):.0f}-{float(z.max()):.0f} mm, outside the scene prior ({opts.prior}): "
                "if the rig was moved, state its distance in campaign.json (rig.distance_mm) or "
                "measure the scene again from this session's frames",
            )
    prior = f"; expected {opts.prior}" if opts.prior else ""
    return FrameError(
        "no_pairs", f"no left-right marker pair fits the epipolar geometry (refused: {rejected}){prior}"
    )


def measure_pair(
    left: Image, right: Image, rig: StereoRig, *, options: MeasureOptions | None = None
) -> FrameMeasurement:
    """Marker points of one stereo frame, (H, W) grayscale images; raises FrameError if none."""
    opts = options or MeasureOptions()
    w, h = rig.calibration.image_size
    for side, img in (("left", left), ("right", right)):
        if img.shape != (h, w):
            raise FrameError(
                "image_size",
                f"the {side} image is {img.shape[1]} x {img.shape[0]}, the calibration's {w} x {h}",
            )
    det_l, det_r = detect_markers_many([left, right], opts.detect)
    return measure_detections(det_l, det_r, rig, options=opts)


def refine_with_bias(
    measurement: FrameMeasurement,
    normal_rig: FloatArray,
    diameter_mm: FloatArray | float,
    rig: StereoRig,
    *,
    method: Literal["points", "q"] = "points",
) -> FrameMeasurement:
    """The measurement with centres corrected for perspective bias and points triangulated again.

    ``normal_rig`` (3,) or (N, 3): the markers' plane normal in the rig frame (the blade's,
    close to the shaft axis); ``diameter_mm`` (N,) or scalar. The first triangulation
    serves as the disks' 3D centres (the bias changes by ~1e-5 px per mm of position).
    """
    return refine_many_with_bias([measurement], normal_rig, diameter_mm, rig, method=method)[0]


def refine_many_with_bias(
    measurements: Sequence[FrameMeasurement],
    normal_rig: FloatArray,
    diameter_mm: FloatArray | float,
    rig: StereoRig,
    *,
    method: Literal["points", "q"] = "points",
) -> list[FrameMeasurement]:
    """:func:`refine_with_bias` of many frames at once, each frame's result the same as alone.

    Every point is corrected and triangulated on its own, so the frames' points go through
    the camera model together: a few calls over all of them instead of a few a frame (a
    revolution's live fit was mostly that overhead). ``normal_rig`` (3,) for every point or
    (N, 3) one a point of all the frames; ``diameter_mm`` a scalar or (N,) likewise.
    """
    sizes = [len(m) for m in measurements]
    total = sum(sizes)
    if total == 0:
        return list(measurements)
    cat = [m for m in measurements if len(m)]
    uv_l0 = np.concatenate([m.uv_left for m in cat])
    uv_r0 = np.concatenate([m.uv_right for m in cat])
    xyz0 = np.concatenate([m.xyz_rig_mm for m in cat])
    res0 = np.concatenate([m.residual_px for m in cat])
    cov0 = np.concatenate([m.cov_mm2 for m in cat])
    sigma = np.concatenate([m.sigma_px for m in cat])
    nrm = np.broadcast_to(np.asarray(normal_rig, dtype=np.float64), (total, 3))
    uv_l = correct_bias(uv_l0, rig.left, xyz0, nrm, diameter_mm)
    uv_r = correct_bias(uv_r0, rig.right, xyz0, nrm, diameter_mm)
    xyz2, res, cov = triangulate_pairs(uv_l, uv_r, sigma, rig, method)
    # Keep the first point where the correction cannot be trusted (a disk seen edge-on has
    # no area to take a centroid of, so its bias is undefined) or made things worse.
    ok = (
        np.isfinite(uv_l).all(axis=1)
        & np.isfinite(uv_r).all(axis=1)
        & np.isfinite(xyz2).all(axis=1)
        & np.isfinite(cov).all(axis=(1, 2))
        & (res <= np.maximum(res0, 1e-12) * 1.5 + 0.05)
    )
    if not ok.all():
        uv_l = np.where(ok[:, None], uv_l, uv_l0)
        uv_r = np.where(ok[:, None], uv_r, uv_r0)
        xyz2 = np.where(ok[:, None], xyz2, xyz0)
        res = np.where(ok, res, res0)
        cov = np.where(ok[:, None, None], cov, cov0)
    out: list[FrameMeasurement] = []
    start = 0
    for m, n in zip(measurements, sizes, strict=True):
        if n == 0:
            out.append(m)
            continue
        sl = slice(start, start + n)
        start += n
        out.append(
            replace(m, uv_left=uv_l[sl], uv_right=uv_r[sl], xyz_rig_mm=xyz2[sl], residual_px=res[sl],
                    cov_mm2=cov[sl], rejected=dict(m.rejected))
        )  # fmt: skip
    return out
