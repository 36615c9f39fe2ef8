"""The paper's standard-part test (its Table 2) as a tool: known distances measured again and again.

Two markers a known distance apart (90 mm and 500 mm in the paper) are placed at about
5 m, their segment across the optical axis, at 45 deg to it and along it, and measured
``repeats`` times (50 in the paper) through detection, matching and triangulation. Each
row gives the mean measured distance, its standard deviation and the RMS error.

The images are rendered here from the calibration (exact disk coverage, Gaussian blur,
read and shot noise; see :mod:`flapscope.vision.disks`). Along the optical axis the two
disks would hide each other, so a row's segment is tilted from the asked angle just as
far as needed for both images to stand 1.3 diameters apart in both views; each row
reports the angle actually used.

The angle check (:func:`angle_check`) is the same test for an angle, the one a pair of
chordwise markers measures (a blade section's pitch, flapscope.rotor.torsion): a plate with
two markers ``separation_mm`` apart across the optical axis, facing the cameras, tilted by a
known angle about the plate's line perpendicular to the pair (so that one marker moves away
from the cameras and the other towards them, as a pitched chord seen from below), measured
``repeats`` times. The angle measured is atan2(d . a, d . x) of the segment d between the two
points, a the mean optical axis and x the direction across it that the pair lies along;
each row gives its mean, standard deviation and error against the true tilt.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration
from flapscope.vision.disks import render_disks
from flapscope.vision.markers import detect_markers
from flapscope.vision.measure import (
    FrameError,
    MeasureOptions,
    StereoRig,
    measure_detections,
    refine_with_bias,
)
from flapscope.vision.stereo import MatchOptions

FloatArray = NDArray[np.float64]

PAPER_ROWS: tuple[tuple[str, float, float], ...] = (
    ("across", 90.0, 90.0),
    ("across", 90.0, 500.0),
    ("45 deg", 45.0, 90.0),
    ("45 deg", 45.0, 500.0),
    ("along", 0.0, 90.0),
    ("along", 0.0, 500.0),
)


@dataclass(frozen=True)
class ImageModel:
    """How the test images are formed: grey levels (DN), blur (px), noise (read DN, full well e-)."""

    background_dn: float = 28.0
    marker_dn: float = 218.0
    blur_sigma_px: float = 0.6
    read_noise_dn: float = 1.5
    full_well_e: float = 10000.0
    supersample: int = 12


@dataclass(frozen=True)
class StandardPartRow:
    """One row of Table 2: placement, true distance and what the repeats measured (mm)."""

    placement: str
    angle_deg: float  # segment against the mean optical axis, as rendered
    true_mm: float
    mean_mm: float
    sd_mm: float
    rms_error_mm: float
    n: int
    n_failed: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "placement": self.placement,
            "angle_deg": self.angle_deg,
            "true_mm": self.true_mm,
            "mean_mm": self.mean_mm,
            "sd_mm": self.sd_mm,
            "rms_error_mm": self.rms_error_mm,
            "n": self.n,
            "n_failed": self.n_failed,
        }


@dataclass(frozen=True)
class StandardPartSettings:
    depth_mm: float = 5000.0
    diameter_mm: float = 44.0
    repeats: int = 50
    min_separation: float = 1.3  # image distance between the two disks, in diameters
    correct_bias: bool = True
    image: ImageModel = field(default_factory=ImageModel)
    # A pair along the optical axis changes disparity fast along its image line.
    options: MeasureOptions = field(
        default_factory=lambda: MeasureOptions(match=MatchOptions(max_disparity_slope=3.0))
    )


def _frame(rig: StereoRig) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The pair's middle (3,), mean optical axis (3,) and a unit vector across it towards +x, rig frame."""
    r = rig.calibration.R_array
    c_right = -r.T @ rig.calibration.T_array
    axis = np.array([0.0, 0.0, 1.0]) + r.T @ np.array([0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    across = np.array([1.0, 0.0, 0.0]) - axis[0] * axis
    across /= np.linalg.norm(across)
    return c_right / 2.0, axis, across


def placement(
    rig: StereoRig, angle_deg: float, distance_mm: float, settings: StandardPartSettings
) -> tuple[FloatArray, FloatArray, float]:
    """The two disk centres (2, 3) mm, their normal (3,) and the angle used (deg); see the module docstring.

    The pair is moved sideways (in 300 mm steps) where needed so that it keeps the same
    order along its line in both views: a segment that passes between the two cameras'
    lines of sight shows its ends in opposite orders, which no stereo rig can match by order.
    """
    base, axis, across = _frame(rig)
    normal = -axis
    rect = rig.rectification
    for extra in np.arange(0.0, 90.5, 1.0):
        ang = min(angle_deg + extra, 90.0)
        th = np.radians(ang)
        direction = np.cos(th) * axis + np.sin(th) * across
        for shift in (0.0, -300.0, 300.0, -600.0, 600.0, -900.0, 900.0):
            middle = base + settings.depth_mm * axis + shift * across
            pts = middle + np.outer([-0.5, 0.5], distance_mm * direction)
            if _separate(rig, pts, settings) and _same_order(
                rect.rectify_left(rig.left.project(pts)), rect.rectify_right(rig.right.project(pts))
            ):
                return pts, normal, float(ang)
    raise ValueError(f"no placement of a {distance_mm} mm pair keeps its images apart and in order")


def _separate(rig: StereoRig, pts: FloatArray, settings: StandardPartSettings) -> bool:
    w, h = rig.calibration.image_size
    for cam in (rig.left, rig.right):
        uv = cam.project(pts)
        if np.any(uv < 40) or np.any(uv[:, 0] > w - 40) or np.any(uv[:, 1] > h - 40):
            return False
        scale = cam.K[0, 0] * settings.diameter_mm / cam.to_camera(pts)[:, 2].mean()
        if np.hypot(*(uv[0] - uv[1])) < settings.min_separation * scale:
            return False
    return True


def _same_order(rect_left: FloatArray, rect_right: FloatArray) -> bool:
    u = rect_left[1] - rect_left[0]
    return bool(u @ (rect_right[1] - rect_right[0]) > 0.25 * (u @ u))


Patch = tuple[int, int, int, int, FloatArray]


def _render_clean(
    rig: StereoRig, pts: FloatArray, normal: FloatArray, settings: StandardPartSettings
) -> list[tuple[NDArray[np.uint8], list[Patch]]]:
    """Per view: the noise-free ground frame (uint8) and the float patches around the disks."""
    w, h = rig.calibration.image_size
    im = settings.image
    out = []
    for cam in (rig.left, rig.right):
        img = np.full((h, w), im.background_dn, dtype=np.float64)
        render_disks(
            img,
            cam,
            pts,
            np.tile(normal, (2, 1)),
            settings.diameter_mm,
            im.marker_dn,
            blur_sigma_px=im.blur_sigma_px,
            supersample=im.supersample,
        )
        patches: list[Patch] = []
        for x, y in cam.project(pts):
            x0, x1 = max(int(x) - 24, 0), min(int(x) + 25, w)
            y0, y1 = max(int(y) - 24, 0), min(int(y) + 25, h)
            patches.append((y0, y1, x0, x1, img[y0:y1, x0:x1].copy()))
        ground = np.full((h, w), round(im.background_dn), dtype=np.uint8)
        out.append((ground, patches))
    return out


def _noisy(
    views: list[tuple[NDArray[np.uint8], list[Patch]]],
    settings: StandardPartSettings,
    rng: np.random.Generator,
) -> list[NDArray[np.uint8]]:
    """Both views with read and shot noise near the disks (the detector looks nowhere else)."""
    im = settings.image
    gain = 255.0 / im.full_well_e
    out = []
    for ground, patches in views:
        img = ground.copy()
        for y0, y1, x0, x1, patch in patches:
            sigma = np.sqrt(im.read_noise_dn**2 + gain * np.maximum(patch, 0.0))
            noisy = patch + sigma * rng.standard_normal(patch.shape)
            img[y0:y1, x0:x1] = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        out.append(img)
    return out


def standard_part_table(
    calibration: Calibration,
    *,
    rows: tuple[tuple[str, float, float], ...] = PAPER_ROWS,
    settings: StandardPartSettings | None = None,
    seed: int = 0,
) -> list[StandardPartRow]:
    """Table 2 for ``rows`` of (placement name, angle to the optical axis deg, true distance mm)."""
    cfg = settings or StandardPartSettings()
    rig = StereoRig.from_calibration(calibration)
    rng = np.random.default_rng(seed)
    table = []
    for name, angle, dist in rows:
        pts, normal, used = placement(rig, angle, dist, cfg)
        clean = _render_clean(rig, pts, normal, cfg)
        found: list[float] = []
        failed = 0
        for _ in range(cfg.repeats):
            left, right = _noisy(clean, cfg, rng)
            try:
                fm = measure_detections(
                    detect_markers(left, cfg.options.detect),
                    detect_markers(right, cfg.options.detect),
                    rig,
                    options=cfg.options,
                )
            except FrameError:
                failed += 1
                continue
            if len(fm) != 2:
                failed += 1
                continue
            if cfg.correct_bias:
                fm = refine_with_bias(fm, normal, cfg.diameter_mm, rig)
            found.append(float(np.linalg.norm(fm.xyz_rig_mm[0] - fm.xyz_rig_mm[1])))
        d = np.array(found)
        if d.size == 0:
            raise ValueError(f"row {name} {dist} mm: no repeat measured both markers")
        table.append(
            StandardPartRow(
                placement=name,
                angle_deg=used,
                true_mm=dist,
                mean_mm=float(d.mean()),
                sd_mm=float(d.std(ddof=1)) if d.size > 1 else 0.0,
                rms_error_mm=float(np.sqrt(np.mean((d - dist) ** 2))),
                n=int(d.size),
                n_failed=failed,
            )
        )
    return table


def format_table(rows: list[StandardPartRow]) -> str:
    """Table 2 as text, one line a row."""
    lines = ["placement  angle  true mm   mean mm   sd mm   rms err mm   n  failed"]
    for r in rows:
        lines.append(
            f"{r.placement:<9} {r.angle_deg:5.1f} {r.true_mm:8.1f} {r.mean_mm:9.3f} {r.sd_mm:7.3f} "
            f"{r.rms_error_mm:11.3f} {r.n:4d} {r.n_failed:6d}"
        )
    return "\n".join(lines)


ANGLE_TILTS_DEG: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0)


@dataclass(frozen=True)
class AngleCheckRow:
    """One tilt of the angle check: true tilt, what the repeats measured (deg), the pair's spacing."""

    tilt_deg: float
    separation_mm: float
    mean_deg: float
    sd_deg: float
    error_deg: float  # mean minus the true tilt
    rms_error_deg: float
    n: int
    n_failed: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def tilted_pair(
    rig: StereoRig, tilt_deg: float, separation_mm: float, settings: StandardPartSettings
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The two disk centres (2, 3) mm (the + end second), the plate's normal (3,), and the
    frame of the angle: the mean optical axis a (3,) and the direction x across it, rig frame."""
    base, axis, across = _frame(rig)
    th = np.radians(tilt_deg)
    direction = np.cos(th) * across + np.sin(th) * axis
    normal = np.sin(th) * across - np.cos(th) * axis
    middle = base + settings.depth_mm * axis
    pts = middle + np.outer([-0.5, 0.5], separation_mm * direction)
    if not _separate(rig, pts, settings):
        raise ValueError(
            f"a {separation_mm} mm pair at {settings.depth_mm} mm does not stand apart in the images"
        )
    return pts, normal, axis, across


def angle_check(
    calibration: Calibration,
    *,
    tilts_deg: tuple[float, ...] = ANGLE_TILTS_DEG,
    separation_mm: float = 65.0,
    settings: StandardPartSettings | None = None,
    seed: int = 0,
) -> list[AngleCheckRow]:
    """The angle check of the module docstring, one row per tilt (deg), ``repeats`` each."""
    cfg = settings or StandardPartSettings()
    rig = StereoRig.from_calibration(calibration)
    rng = np.random.default_rng(seed)
    table = []
    for tilt in tilts_deg:
        pts, normal, axis, across = tilted_pair(rig, tilt, separation_mm, cfg)
        clean = _render_clean(rig, pts, normal, cfg)
        found: list[float] = []
        failed = 0
        for _ in range(cfg.repeats):
            left, right = _noisy(clean, cfg, rng)
            try:
                fm = measure_detections(
                    detect_markers(left, cfg.options.detect),
                    detect_markers(right, cfg.options.detect),
                    rig,
                    options=cfg.options,
                )
            except FrameError:
                failed += 1
                continue
            if len(fm) != 2:
                failed += 1
                continue
            if cfg.correct_bias:
                fm = refine_with_bias(fm, normal, cfg.diameter_mm, rig)
            p = fm.xyz_rig_mm[np.argsort(fm.xyz_rig_mm @ across)]
            d = p[1] - p[0]
            found.append(float(np.degrees(np.arctan2(d @ axis, d @ across))))
        a = np.array(found)
        if a.size == 0:
            raise ValueError(f"tilt {tilt} deg: no repeat measured both markers")
        table.append(
            AngleCheckRow(
                tilt_deg=float(tilt),
                separation_mm=float(separation_mm),
                mean_deg=float(a.mean()),
                sd_deg=float(a.std(ddof=1)) if a.size > 1 else 0.0,
                error_deg=float(a.mean() - tilt),
                rms_error_deg=float(np.sqrt(np.mean((a - tilt) ** 2))),
                n=int(a.size),
                n_failed=failed,
            )
        )
    return table


def format_angle_table(rows: list[AngleCheckRow]) -> str:
    """The angle check as text, one line a tilt."""
    lines = ["tilt deg  pair mm  mean deg  sd deg  error deg  rms err deg   n  failed"]
    for r in rows:
        lines.append(
            f"{r.tilt_deg:8.2f} {r.separation_mm:8.1f} {r.mean_deg:9.4f} {r.sd_deg:7.4f} {r.error_deg:+10.4f} "
            f"{r.rms_error_deg:12.4f} {r.n:4d} {r.n_failed:6d}"
        )
    return "\n".join(lines)
