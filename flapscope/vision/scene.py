"""What a rig's frames show, measured from the frames: the scene prior of detection and matching.

Detection needs to know how large the markers look (its candidate pass is sized for them)
and matching how far away they are (a disparity window settles alignments that order along
the blade cannot). Neither is assumed from a rig's usual shape. Both come from
:func:`probe_scene`, a first pass over a few frames (normally the reference session's)
with the epipolar constraint alone:

1. the image's data range (8-bit, or 10 to 16 bits of data in a 16-bit file) from its
   largest pixel values, so that intensity thresholds mean the same on every camera;
2. detection at a ladder of marker sizes (5 px up to an eighth of the short image side),
   each matched left to right with any positive disparity, triangulated, and kept where
   both views reproject within a pixel; the size that gives the most such pairs wins;
3. robust statistics of the matched markers: their rectified depths, image diameters,
   axis ratios and the change of disparity along the blade.

The prior is those statistics widened by margins that cover what the measured sessions do
differently from the probed ones (flap, coning, the rotor tilting under cyclic):
:func:`prior_from_measurements`. A campaign may state its rig's distance
(campaign.json ``rig.distance_mm``); the depth window then comes from that statement and
only the image range and marker shapes from the frames. Every prior says where it came
from (``source``), and a frame it refuses says so (:mod:`flapscope.vision.measure`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, Campaign
from flapscope.vision.blade_lines import BladeSplit, group_lines
from flapscope.vision.markers import DetectOptions, Image, detect_markers_many
from flapscope.vision.measure import FrameError, MeasureOptions, StereoRig, measure_detections
from flapscope.vision.stereo import MatchOptions

FloatArray = NDArray[np.float64]

SCENE_FORMAT = "flapscope.scene/1"
# Margins of the depth window over the probed depths: the measured sessions flap and cone
# (up to ~7 % of R at the tip in the paper) and the rotor tilts under cyclic; 15 % of the
# depth plus 20 % of R covers those with room to spare and stays far from the factor of two
# that a shifted alignment along the baseline produces.
DEPTH_MARGIN_FRACTION = 0.15
DEPTH_MARGIN_RADIUS = 0.2
# Marker size bounds around the probed sizes (scaled to the window's depths).
SIZE_MARGIN_LOW = 0.8
SIZE_MARGIN_HIGH = 1.25
# The probe's own, deliberately loose, bounds.
PROBE_MIN_AXIS_RATIO = 0.3
PROBE_MAX_SLOPE = 5.0
PROBE_MIN_PX = 5.0
PROBE_STEP = 1.6
# Tightest shape bound the prior may set (the detector's default, 57 deg of tilt), and the
# loosest (76 deg: centres of disks seen that obliquely are poor, but better than none).
DEFAULT_MIN_AXIS_RATIO = 0.55
LOOSEST_MIN_AXIS_RATIO = 0.25
CONTRAST_8BIT_DN = 25.0  # the detector's candidate threshold at 8 bits


class SceneError(ValueError):
    """No frame of the probe shows a stereo marker pair; the message says what was tried."""


@dataclass(frozen=True)
class ScenePrior:
    """What detection and matching expect of a rig's frames, and where that came from.

    near_mm, far_mm: the window of rectified depths (mm) a marker pair may have;
    marker_px: (smallest, largest) expected image diameter (px, the major axis);
    min_axis_ratio: the smallest minor/major axis ratio of a marker image;
    max_disparity_slope: the largest change of disparity per pixel along a blade;
    white_level: the data's largest value (255 for 8-bit data, 4095 for 12 bits in a
    16-bit file); source: in words, where the numbers come from; stats: the measured
    figures (frames probed, pairs, depth and size quantiles).
    """

    near_mm: float
    far_mm: float
    marker_px: tuple[float, float]
    min_axis_ratio: float
    max_disparity_slope: float
    white_level: float
    source: str
    stats: Mapping[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        """One line: the windows and their source, for messages."""
        return (
            f"depths {self.near_mm:.0f}-{self.far_mm:.0f} mm, markers {self.marker_px[0]:.1f}-"
            f"{self.marker_px[1]:.1f} px across ({self.source})"
        )

    def detect_options(self) -> DetectOptions:
        """Detection sized for the markers this prior expects."""
        lo, hi = self.marker_px
        # The candidate pass samples every stride-th pixel: 3.5 samples across the smallest
        # marker still find it whole.
        stride = int(np.clip(np.floor(lo / 3.5), 1, 4))
        return DetectOptions(
            stride=stride,
            min_diameter_px=lo,
            max_diameter_px=hi,
            min_axis_ratio=self.min_axis_ratio,
            min_contrast_dn=CONTRAST_8BIT_DN * self.white_level / 255.0,
        )

    def match_options(self, rig: StereoRig, *, pitch_mm: float | None) -> MatchOptions:
        """Matching limited to this prior's depths and disparity slopes."""
        return rig.rectification.match_options(
            self.near_mm, self.far_mm, pitch_mm=pitch_mm, max_disparity_slope=self.max_disparity_slope
        )

    def measure_options(
        self, rig: StereoRig, *, pitch_mm: float | None, blades: BladeSplit | None = None
    ) -> MeasureOptions:
        """The per-frame options of this prior, with what a refusal should name; ``blades``:
        the campaign's :class:`BladeSplit` when it marks several blades."""
        return MeasureOptions(
            detect=self.detect_options(),
            match=self.match_options(rig, pitch_mm=pitch_mm),
            wide_match=epipolar_only(rig, pitch_mm=pitch_mm),
            prior=self.describe(),
            max_residual_px=_max_residual(rig.calibration),
            blades=blades,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": SCENE_FORMAT,
            "near_mm": self.near_mm,
            "far_mm": self.far_mm,
            "marker_px": list(self.marker_px),
            "min_axis_ratio": self.min_axis_ratio,
            "max_disparity_slope": self.max_disparity_slope,
            "white_level": self.white_level,
            "source": self.source,
            "stats": dict(self.stats),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ScenePrior:
        """The inverse of :meth:`to_dict`; ValueError on a missing or malformed field."""
        try:
            lo, hi = (float(v) for v in data["marker_px"])
            return cls(
                near_mm=float(data["near_mm"]),
                far_mm=float(data["far_mm"]),
                marker_px=(lo, hi),
                min_axis_ratio=float(data["min_axis_ratio"]),
                max_disparity_slope=float(data["max_disparity_slope"]),
                white_level=float(data["white_level"]),
                source=str(data["source"]),
                stats=dict(data.get("stats", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"ScenePrior.from_dict: missing or malformed field: {exc}") from exc


def _max_residual(calibration: Calibration) -> float:
    """Reprojection bound of a pair (px): 1 px, or six times a poorer calibration's RMS."""
    rms = calibration.rms_px or 0.0
    return max(1.0, 6.0 * float(rms))


def epipolar_only(rig: StereoRig, *, pitch_mm: float | None) -> MatchOptions:
    """Matching by the epipolar constraint alone: any depth in front of the rig."""
    w, h = rig.calibration.image_size
    return MatchOptions(
        min_disparity_px=0.25,
        max_disparity_px=4.0 * float(math.hypot(w, h)),
        max_disparity_slope=PROBE_MAX_SLOPE,
        pitch_mm=pitch_mm,
        max_dy_px=max(1.5, _max_residual(rig.calibration) * 1.5),
    )


def white_level(images: Sequence[Image]) -> float:
    """The data's white level: 255 for 8-bit images; for 16-bit ones 2^b - 1 with b the
    fewest bits (8 to 16) that hold the largest pixel value seen."""
    if all(im.dtype == np.uint8 for im in images):
        return 255.0
    top = max(int(im.max()) for im in images)
    bits = int(np.clip(math.ceil(math.log2(top + 1)), 8, 16)) if top > 0 else 8
    return float(2**bits - 1)


def layout_pitch_mm(campaign: Campaign) -> float | None:
    """The median spacing (mm) of neighbouring markers on the lowest-numbered marked blade."""
    blade = min(m.blade for m in campaign.markers)
    radii = np.sort([m.radius_mm for m in campaign.markers if m.blade == blade])
    return float(np.median(np.diff(radii))) if radii.size > 1 else None


@dataclass(frozen=True)
class _Probed:
    """The matched markers of the probe at one size: rectified depth, diameter, axis ratio."""

    depth_mm: FloatArray
    diameter_px: FloatArray
    axis_ratio: FloatArray
    slopes: FloatArray
    frames_with_pairs: int
    pairs: int
    residual_px: float
    problems: tuple[str, ...]


def _probe_at(
    frames: Sequence[tuple[Image, Image]],
    rig: StereoRig,
    detect: DetectOptions,
    match: MatchOptions,
    max_residual_px: float,
    blades: BladeSplit | None = None,
) -> _Probed:
    depth: list[FloatArray] = []
    diam: list[FloatArray] = []
    ratio: list[FloatArray] = []
    slopes: list[float] = []
    residuals: list[FloatArray] = []
    problems: list[str] = []
    framed = 0
    opts = MeasureOptions(detect=detect, match=match, max_residual_px=max_residual_px, blades=blades)
    rect = rig.rectification
    for left, right in frames:
        det_l, det_r = detect_markers_many([left, right], detect)
        try:
            m = measure_detections(det_l, det_r, rig, options=opts)
        except FrameError as exc:
            problems.append(str(exc))
            continue
        framed += 1
        el = rect.epipolar_left(m.uv_left)
        er = rect.epipolar_right(m.uv_right)
        d = el[:, 0] - er[:, 0]
        depth.append(rect.depth_mm(d))
        residuals.append(m.residual_px)
        for det, uv in ((det_l, m.uv_left), (det_r, m.uv_right)):
            idx = np.argmin(np.linalg.norm(det.centres[None, :, :] - uv[:, None, :], axis=2), axis=1)
            diam.append(det.axes[idx, 0])
            ratio.append(det.axes[idx, 1] / np.maximum(det.axes[idx, 0], 1e-9))
        for line in group_lines(np.column_stack([el, d]), m.group):  # one blade line at a time
            if len(line) >= 3:
                s = line[:, :2] @ _line_direction(line[:, :2])
                slopes.append(abs(float(np.polyfit(s - s.mean(), line[:, 2], 1)[0])))
    res = _cat(residuals)
    return _Probed(
        _cat(depth),
        _cat(diam),
        _cat(ratio),
        np.array(slopes),
        framed,
        int(res.size),
        float(np.median(res)) if res.size else math.inf,
        tuple(problems),
    )


def _cat(parts: list[FloatArray]) -> FloatArray:
    return np.concatenate(parts) if parts else np.zeros(0)


def _line_direction(points: FloatArray) -> FloatArray:
    q = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    return np.asarray(vt[0], dtype=np.float64)


def _inliers(x: FloatArray) -> FloatArray:
    """``x`` without values more than 5 robust sigmas (MAD) from its median."""
    med = float(np.median(x))
    mad = 1.4826 * float(np.median(np.abs(x - med)))
    if mad <= 0.0:
        return x
    return x[np.abs(x - med) <= 5.0 * mad]


def size_ladder(image_size: tuple[int, int]) -> tuple[float, ...]:
    """Marker diameters (px) the probe tries: from 5 px by factors of 1.6 to an eighth of the short side."""
    top = min(image_size) / 8.0
    out = [PROBE_MIN_PX]
    while out[-1] * PROBE_STEP <= top:
        out.append(out[-1] * PROBE_STEP)
    return tuple(out)


def probe_scene(
    frames: Sequence[tuple[Image, Image]],
    campaign: Campaign,
    calibration: Calibration,
    *,
    rig: StereoRig | None = None,
    where: str = "the probed frames",
) -> ScenePrior:
    """The scene prior of a rig from a few of its stereo frames (left, right), (H, W) images.

    ``where`` names the frames in the prior's source and in errors (e.g. "6 frames of
    session '50rpm-col0'"). A campaign that states ``rig.distance_mm`` takes its depth
    window from that; the frames still give the data range and the markers' shapes.
    Raises SceneError when no frame shows a stereo marker pair at any size.
    """
    if not frames:
        raise SceneError(f"no frames to measure the scene from ({where})")
    stereo = rig if rig is not None else StereoRig.from_calibration(calibration)
    white = white_level([im for pair in frames for im in pair])
    pitch = layout_pitch_mm(campaign)
    wide = epipolar_only(stereo, pitch_mm=pitch)
    max_res = _max_residual(calibration)
    best: _Probed | None = None
    best_size = 0.0
    tried: list[str] = []
    for size in size_ladder(calibration.image_size):
        detect = replace(
            DetectOptions.for_marker_size(size),
            min_axis_ratio=PROBE_MIN_AXIS_RATIO,
            min_contrast_dn=CONTRAST_8BIT_DN * white / 255.0,
        )
        probed = _probe_at(frames, stereo, detect, wide, max_res, BladeSplit.of_campaign(campaign))
        tried.append(f"{size:.0f} px: {probed.pairs} pairs")
        if best is None or (probed.pairs, -probed.residual_px) > (best.pairs, -best.residual_px):
            best, best_size = probed, size
    assert best is not None
    if best.pairs == 0:
        first = best.problems[0] if best.problems else "no marker found"
        raise SceneError(
            f"no stereo marker pair in {where} at any marker size from {PROBE_MIN_PX:.0f} to "
            f"{size_ladder(calibration.image_size)[-1]:.0f} px with any depth in front of the rig "
            f"(first problem: {first}): check that the images show the markers and that the "
            "calibration is this rig's (left and right not swapped)"
        )
    return prior_from_measurements(
        depth_mm=best.depth_mm,
        diameter_px=best.diameter_px,
        axis_ratio=best.axis_ratio,
        slopes=best.slopes,
        white=white,
        campaign=campaign,
        stated_distance_mm=campaign.rig_distance_mm,
        source=where,
        stats={
            "frames": len(frames),
            "frames_with_pairs": best.frames_with_pairs,
            "pairs": best.pairs,
            "probe_size_px": round(best_size, 2),
            "median_residual_px": round(best.residual_px, 4),
            "tried": tried,
        },
    )


def prior_from_measurements(
    *,
    depth_mm: FloatArray,
    diameter_px: FloatArray,
    axis_ratio: FloatArray,
    slopes: FloatArray,
    white: float,
    campaign: Campaign,
    stated_distance_mm: float | None,
    source: str,
    stats: Mapping[str, Any],
) -> ScenePrior:
    """The prior from matched markers' rectified depths (K,) mm, image diameters (2K,) px and
    axis ratios (2K,), and per-frame disparity slopes; see the module docstring for margins."""
    z = _inliers(np.asarray(depth_mm, dtype=np.float64))
    tip = campaign.rotor.tip_radius_mm
    z_lo, z_hi = float(z.min()), float(z.max())
    measured: dict[str, Any] = {
        "depth_mm": [round(z_lo, 1), round(float(np.median(z)), 1), round(z_hi, 1)],
        "marker_px": [round(float(np.min(diameter_px)), 2), round(float(np.max(diameter_px)), 2)],
    }
    margin = DEPTH_MARGIN_FRACTION * z_hi + DEPTH_MARGIN_RADIUS * tip
    near = max(z_lo - margin, 0.3 * z_lo)
    far = z_hi + margin
    # Image size scales as 1/depth: each measured marker at its depth, moved to the window's
    # ends. Sizes always follow the measured depths (a fact of the frames), even when the
    # depth window is the campaign's statement.
    diam = np.asarray(diameter_px, dtype=np.float64)
    depth2 = np.repeat(np.asarray(depth_mm, dtype=np.float64), 2)
    size_depth = _inliers(diam * depth2) if diam.size == depth2.size else diam * float(np.median(z))
    lo = SIZE_MARGIN_LOW * float(size_depth.min()) / far
    hi = SIZE_MARGIN_HIGH * float(size_depth.max()) / near
    why = f"measured on {source}"
    if stated_distance_mm is not None:
        d = float(stated_distance_mm)
        near, far = max(d - max(0.3 * d, 1.2 * tip), 0.3 * d), d + max(0.3 * d, 1.2 * tip)
        why = f"campaign.json rig.distance_mm = {stated_distance_mm:g}"
        # Whether the frames agree with the statement (the doctor says so if not).
        measured["stated_distance_agrees"] = bool(near < float(np.median(z)) < far)
    ratio = np.asarray(axis_ratio, dtype=np.float64)
    min_ratio = DEFAULT_MIN_AXIS_RATIO
    if ratio.size:
        min_ratio = float(np.clip(0.85 * float(np.quantile(ratio, 0.02)), LOOSEST_MIN_AXIS_RATIO, min_ratio))
    s = np.asarray(slopes, dtype=np.float64)
    top_slope = float(s.max()) if s.size else 0.5
    return ScenePrior(
        near_mm=round(near, 1),
        far_mm=round(far, 1),
        marker_px=(round(max(lo, 3.0), 2), round(hi, 2)),
        min_axis_ratio=round(min_ratio, 3),
        max_disparity_slope=round(max(3.0 * top_slope, top_slope + 0.05), 4),
        white_level=white,
        source=why,
        stats={**dict(stats), **measured},
    )


__all__ = [
    "SCENE_FORMAT",
    "SceneError",
    "ScenePrior",
    "epipolar_only",
    "layout_pitch_mm",
    "prior_from_measurements",
    "probe_scene",
    "size_ladder",
    "white_level",
]
