"""Will this campaign work? The rig's geometry, the first reference frames' matches, plain warnings.

``flapscope doctor CAMPAIGN_DIR`` and the platform's check at upload call
:func:`diagnose` before an engineer waits for a whole campaign: the geometry of the rig
from its calibration (:func:`rig_geometry`: baseline, the angle between the optical axes
and where they cross, the depth resolution at the rotor), the scene measured from the
first reference frames (:mod:`flapscope.vision.scene`: marker sizes, depths), each probed
frame measured with that scene (markers found, pairs, residuals), and a list of findings,
each an ``error`` (this will not work) or a ``warning`` (this will work poorly), saying
what is wrong and what to do.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from flapscope.formats import Calibration, Campaign, Session
from flapscope.vision.blade_lines import BladeSplit
from flapscope.vision.markers import Image, detect_markers_many
from flapscope.vision.measure import FrameError, StereoRig, measure_detections
from flapscope.vision.scene import SceneError, ScenePrior, layout_pitch_mm, probe_scene

Severity = Literal["error", "warning"]
CENTRE_SIGMA_PX = 0.02  # what the detector achieves on sharp markers (README, detection)
MAX_CALIBRATION_RMS_PX = 0.5
MIN_MARKER_PX = 8.0
MIN_MATCHED_SHARE = 0.5
MAX_FLAP_SIGMA_MM = 1.0  # one frame's flap scatter from centre noise alone


@dataclass(frozen=True)
class Finding:
    """Something a person should know before processing: how bad, what, and what to do."""

    severity: Severity
    what: str

    def to_dict(self) -> dict[str, str]:
        return {"severity": self.severity, "what": self.what}


@dataclass(frozen=True)
class RigGeometry:
    """The stereo rig from its calibration (rig frame = the left camera's, mm, deg).

    axes_angle_deg: between the two optical axes; crossing_mm: distance along the left
    axis to where the axes pass closest (None when parallel; negative when they diverge,
    crossing behind the cameras); crossing_gap_mm: how far apart they pass there;
    baseline_axis: ``"horizontal"`` or ``"vertical"`` in the rectified images, and
    right_side: where the right camera sits seen from the left one (``"+x"``, ``"-x"``,
    ``"+y"``, ``"-y"``).
    """

    baseline_mm: float
    axes_angle_deg: float
    crossing_mm: float | None
    crossing_gap_mm: float | None
    baseline_axis: str
    right_side: str
    focal_px: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "baseline_mm": round(self.baseline_mm, 3),
            "axes_angle_deg": round(self.axes_angle_deg, 4),
            "crossing_mm": None if self.crossing_mm is None else round(self.crossing_mm, 1),
            "crossing_gap_mm": None if self.crossing_gap_mm is None else round(self.crossing_gap_mm, 1),
            "baseline_axis": self.baseline_axis,
            "right_side": self.right_side,
            "focal_px": round(self.focal_px, 3),
        }


def rig_geometry(calibration: Calibration, rig: StereoRig | None = None) -> RigGeometry:
    """The geometry of a calibrated rig (see :class:`RigGeometry`)."""
    stereo = rig if rig is not None else StereoRig.from_calibration(calibration)
    r, t = calibration.R_array, calibration.T_array
    c2 = -r.T @ t  # the right camera's centre in the left frame
    d1 = np.array([0.0, 0.0, 1.0])
    d2 = r.T @ d1
    cosang = float(np.clip(d1 @ d2, -1.0, 1.0))
    angle = math.degrees(math.acos(cosang))
    crossing: float | None = None
    gap: float | None = None
    if 1.0 - cosang * cosang > 1e-10:
        # Closest points of the lines s d1 and c2 + u d2.
        w0 = -c2
        s = (cosang * float(d2 @ w0) - float(d1 @ w0)) / (1.0 - cosang * cosang)
        u = (float(d2 @ w0) - cosang * float(d1 @ w0)) / (1.0 - cosang * cosang)
        crossing = s
        gap = float(np.linalg.norm(s * d1 - (c2 + u * d2)))
    k = int(np.argmax(np.abs(c2[:2])))
    side = ("+" if c2[k] > 0 else "-") + "xy"[k]
    rect = stereo.rectification
    return RigGeometry(
        baseline_mm=float(np.linalg.norm(t)),
        axes_angle_deg=angle,
        crossing_mm=crossing,
        crossing_gap_mm=gap,
        baseline_axis="vertical" if rect.axis == 1 else "horizontal",
        right_side=side,
        focal_px=float(rect.P1[0, 0]),
    )


@dataclass(frozen=True)
class FrameCheck:
    """One probed frame measured with the scene prior: markers found, pairs, residual, or why not."""

    name: str
    pairs: int
    left_markers: int
    right_markers: int
    median_residual_px: float | None
    error: str | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "frame": self.name,
            "pairs": self.pairs,
            "left_markers": self.left_markers,
            "right_markers": self.right_markers,
            "median_residual_px": None
            if self.median_residual_px is None
            else round(self.median_residual_px, 4),
            "error": self.error,
        }


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose` found: geometry, scene, frames, resolution at the rotor, findings."""

    geometry: RigGeometry | None
    scene: ScenePrior | None
    frames: tuple[FrameCheck, ...]
    resolution: dict[str, float]
    findings: tuple[Finding, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        """No finding is an error."""
        return not any(f.severity == "error" for f in self.findings)

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "geometry": None if self.geometry is None else self.geometry.to_dict(),
            "scene": None if self.scene is None else self.scene.to_dict(),
            "resolution": {k: round(v, 4) for k, v in self.resolution.items()},
            "frames": [f.to_dict() for f in self.frames],
            "findings": [f.to_dict() for f in self.findings],
        }

    def text(self) -> str:
        """The diagnosis as lines a person reads."""
        out: list[str] = []
        g = self.geometry
        if g is not None:
            cross = (
                "parallel"
                if g.crossing_mm is None
                else f"cross at {g.crossing_mm:.0f} mm (passing {g.crossing_gap_mm:.0f} mm apart)"
                if g.crossing_mm > 0
                else "diverge (they cross behind the cameras)"
            )
            out.append(
                f"rig: baseline {g.baseline_mm:.1f} mm ({g.baseline_axis}, right camera towards {g.right_side}), "
                f"optical axes {g.axes_angle_deg:.2f} deg apart, {cross}"
            )
        if self.scene is not None:
            s = self.scene
            out.append(f"scene: {s.describe()}")
        if self.resolution:
            r = self.resolution
            out.append(
                f"at the rotor ({r['depth_mm']:.0f} mm): {r['depth_per_px_mm']:.2f} mm of depth per px of "
                f"disparity, {r['lateral_per_px_mm']:.2f} mm per px across; with {CENTRE_SIGMA_PX} px "
                f"centres one frame's point is good to {r['depth_sigma_mm']:.2f} mm in depth"
            )
        for f in self.frames:
            if f.error:
                out.append(f"frame {f.name}: {f.error}")
            else:
                out.append(
                    f"frame {f.name}: {f.left_markers} + {f.right_markers} markers, {f.pairs} pairs, "
                    f"median residual {f.median_residual_px:.3f} px"
                )
        for finding in self.findings:
            out.append(f"{finding.severity}: {finding.what}")
        if not self.findings:
            out.append("no problems found")
        return "\n".join(out)


def diagnose(
    campaign: Campaign,
    calibration: Calibration | None,
    reference: Session | None,
    frames: Sequence[tuple[str, Image, Image]],
    *,
    calibration_error: str | None = None,
) -> Diagnosis:
    """Check a campaign before processing it.

    ``calibration``: the solved calibration (None if it could not be solved:
    ``calibration_error`` says why); ``reference``: the reference session (None if the
    campaign has none); ``frames``: (name, left, right) of a few reference frames, e.g.
    :func:`flapscope.pipeline.probe_frames`'s.
    """
    findings: list[Finding] = []
    if calibration is None:
        findings.append(
            Finding("error", f"the calibration cannot be used: {calibration_error or 'none given'}")
        )
        return Diagnosis(None, None, (), {}, tuple(findings))
    rig = StereoRig.from_calibration(calibration)
    geometry = rig_geometry(calibration, rig)
    if calibration.rms_px is not None and calibration.rms_px > MAX_CALIBRATION_RMS_PX:
        findings.append(
            Finding(
                "warning",
                f"the calibration's RMS reprojection error is {calibration.rms_px:.2f} px (sharp targets give "
                "0.1-0.3 px): points will carry errors of that order; retake blurred or moving target images",
            )
        )
    findings.extend(_reference_findings(campaign, reference))
    if not frames:
        if reference is not None:
            findings.append(
                Finding("error", f"no frame of reference session {reference.label!r} can be read")
            )
        return Diagnosis(geometry, None, (), {}, tuple(findings))
    w, h = calibration.image_size
    sized = [(n, a, b) for n, a, b in frames if a.shape == (h, w) and b.shape == (h, w)]
    for n, a, b in frames:
        if (n, a, b) not in sized:
            findings.append(
                Finding(
                    "error",
                    f"frame {n}: images are {a.shape[1]} x {a.shape[0]} and {b.shape[1]} x {b.shape[0]} px, "
                    f"the calibration is for {w} x {h}: it is not this rig's calibration",
                )
            )
    where = f"{len(sized)} frames of session {reference.label!r}" if reference else f"{len(sized)} frames"
    try:
        scene = probe_scene([(a, b) for _, a, b in sized], campaign, calibration, rig=rig, where=where)
    except SceneError as exc:
        findings.append(Finding("error", str(exc)))
        return Diagnosis(geometry, None, (), {}, tuple(findings))
    options = scene.measure_options(
        rig, pitch_mm=layout_pitch_mm(campaign), blades=BladeSplit.of_campaign(campaign)
    )
    checks: list[FrameCheck] = []
    for name, left, right in sized:
        det_l, det_r = detect_markers_many([left, right], options.detect)
        try:
            m = measure_detections(det_l, det_r, rig, options=options)
        except FrameError as exc:
            checks.append(FrameCheck(name, 0, len(det_l), len(det_r), None, str(exc)))
            continue
        checks.append(FrameCheck(name, len(m), len(det_l), len(det_r), float(np.median(m.residual_px)), None))
    resolution = _resolution(scene, geometry)
    findings.extend(_scene_findings(campaign, scene, checks, resolution))
    return Diagnosis(geometry, scene, tuple(checks), resolution, tuple(findings))


def _reference_findings(campaign: Campaign, reference: Session | None) -> list[Finding]:
    if reference is None:
        return [
            Finding(
                "error",
                "the campaign has no reference session (role 'reference', the slow flat run): the hub frame "
                "and the zero of flap come from it; upload one",
            )
        ]
    azimuths = sorted({f.azimuth_index for f in reference.frames})
    out: list[Finding] = []
    if len(azimuths) < 3:
        out.append(
            Finding(
                "error",
                f"reference session {reference.label!r} has frames at {len(azimuths)} azimuth(s): the hub frame "
                "needs at least 3 (ideally every azimuth of a revolution)",
            )
        )
    step = 360.0 / campaign.azimuths_per_rev
    if len(azimuths) >= 2 and not any((b - a) * step < 180.0 for a, b in itertools.pairwise(azimuths)):
        out.append(
            Finding(
                "error",
                f"reference session {reference.label!r}: no two azimuths are less than 180 deg apart, so the "
                "sense of rotation (which fixes which side is up) cannot be seen",
            )
        )
    if reference.revolutions < 2:
        out.append(
            Finding(
                "warning",
                f"reference session {reference.label!r} has {reference.revolutions} revolution: outliers cannot be "
                "rejected over revolutions; take several",
            )
        )
    return out


def _resolution(scene: ScenePrior, geometry: RigGeometry) -> dict[str, float]:
    depth = float(scene.stats.get("depth_mm", [0, (scene.near_mm + scene.far_mm) / 2, 0])[1])
    per_px = depth * depth / (geometry.focal_px * geometry.baseline_mm)
    return {
        "depth_mm": depth,
        "depth_per_px_mm": per_px,
        "lateral_per_px_mm": depth / geometry.focal_px,
        "depth_sigma_mm": per_px * math.sqrt(2.0) * CENTRE_SIGMA_PX,
    }


def _scene_findings(
    campaign: Campaign, scene: ScenePrior, checks: Sequence[FrameCheck], resolution: dict[str, float]
) -> list[Finding]:
    out: list[Finding] = []
    if scene.stats.get("stated_distance_agrees") is False:
        out.append(
            Finding(
                "error",
                f"campaign.json states rig.distance_mm = {campaign.rig_distance_mm:g}, but the reference frames "
                f"show the markers at {float(scene.stats['depth_mm'][1]):.0f} mm: frames will be refused as "
                "outside the depth window; correct the distance or remove it (it is never needed)",
            )
        )
    blade = min(m.blade for m in campaign.markers)
    expected = sum(1 for m in campaign.markers if m.blade == blade)
    measured_px = scene.stats.get("marker_px", [scene.marker_px[0], scene.marker_px[1]])
    if float(measured_px[0]) < MIN_MARKER_PX:
        out.append(
            Finding(
                "warning",
                f"the smallest markers are {float(measured_px[0]):.1f} px across: centres of markers under "
                f"{MIN_MARKER_PX:.0f} px are less precise; use larger markers or a longer lens",
            )
        )
    if resolution["depth_sigma_mm"] > MAX_FLAP_SIGMA_MM:
        out.append(
            Finding(
                "warning",
                f"depth resolution is {resolution['depth_per_px_mm']:.1f} mm per px of disparity: one frame's "
                f"flap scatters about {resolution['depth_sigma_mm']:.1f} mm from centre noise alone; a wider "
                "baseline or a longer lens helps",
            )
        )
    failed = [c for c in checks if c.error]
    for c in failed:
        out.append(Finding("warning", f"frame {c.name} gives no points: {c.error}"))
    if checks and len(failed) == len(checks):
        out.append(
            Finding("error", "no probed reference frame gives a point: the campaign cannot be processed")
        )
    pairs = [c.pairs for c in checks if not c.error]
    if pairs and float(np.median(pairs)) < MIN_MATCHED_SHARE * expected:
        out.append(
            Finding(
                "warning",
                f"the first reference frames match a median of {float(np.median(pairs)):.0f} of the blade's "
                f"{expected} markers: check that the whole marked blade is in view of both cameras",
            )
        )
    if pairs and max(pairs) < 3:
        out.append(
            Finding("error", "fewer than 3 markers are matched in every probed frame: no blade line to fit")
        )
    res = [c.median_residual_px for c in checks if c.median_residual_px is not None]
    if res and float(np.median(res)) > 0.5:
        out.append(
            Finding(
                "warning",
                f"matched markers reproject {float(np.median(res)):.2f} px off (median): the calibration may not "
                "be this rig's, or the rig moved after it was calibrated",
            )
        )
    return out


__all__ = ["Diagnosis", "Finding", "FrameCheck", "RigGeometry", "diagnose", "rig_geometry"]
