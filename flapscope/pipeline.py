"""A session from frames to results, usable in one process or spread over Celery workers.

Two stages (DESIGN.md):

1. per frame, independent: decode the pair, detect, match and triangulate
   (:class:`Measurer`), giving :class:`FramePoints`: points ordered along the blade, in
   the rig frame, not yet labelled;
2. per session, numbers only: label marker ids by radius from the shaft axis, correct
   the centres' perspective bias, build the hub frame (:func:`reference_result`), or
   compute flap, mode fits, time laws and lead-lag against the reference
   (:func:`session_result`); cyclic deltas across a campaign's sessions
   (:func:`cyclic_results`).

``flapscope process`` (:func:`flapscope.process.process_campaign`) runs both over a
campaign folder; the platform's workers call the same functions on chunks of frames.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flapscope.analysis.cyclic import (
    SessionDescriptor,
    cyclic_delta_at,
    cyclic_delta_per_marker,
    fit_cyclic_sine,
    pair_cyclic_sessions,
)
from flapscope.analysis.harmonics import amplitude_spectrum, fit_marker_law, marker_series
from flapscope.analysis.modes import ModeSet, fit_modes
from flapscope.analysis.paper_law import fit_free_sines, moving_average_3
from flapscope.doctor import Diagnosis, diagnose
from flapscope.formats import Calibration, CalibrationImages, Campaign, Frame, Session
from flapscope.formats.bundle import Bundle
from flapscope.formats.exports import FLAP_COLUMNS
from flapscope.formats.images import Image, ImageError, decode_image
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapResult, FlapTable, ReferenceHeights, compute_flap, reference_heights
from flapscope.rotor.hub import HubFrame, build_hub_frame
from flapscope.rotor.leadlag import LeadLagTable, lead_lag
from flapscope.rotor.points import PointTable
from flapscope.rotor.shaft import axis_from_blade_lines
from flapscope.vision.calibration import calibrate_stereo_images
from flapscope.vision.ids import assign_ids
from flapscope.vision.measure import (
    FrameError,
    FrameMeasurement,
    MeasureOptions,
    StereoRig,
    measure_pair,
    refine_with_bias,
)
from flapscope.vision.scene import SceneError, ScenePrior, layout_pitch_mm, probe_scene

__all__ = [
    "FLAP_COLUMNS",
    "Diagnosis",
    "FrameError",
    "FramePoints",
    "Measurer",
    "ProcessingError",
    "ReferenceResult",
    "ScenePrior",
    "SessionResult",
    "cyclic_results",
    "diagnose",
    "flap_table_of",
    "measure_scene",
    "probe_frames",
    "reference_result",
    "session_result",
    "solve_calibration",
]

MIN_REFERENCE_FRAMES = 3


class ProcessingError(ValueError):
    """A session or campaign that cannot be processed; the message says why and what to do."""


# ---- stage 1: frames -----------------------------------------------------------------------


@dataclass(frozen=True)
class FramePoints:
    """One frame's measured points (stage 1): rig frame, ordered along the blade, unlabelled."""

    revolution: int
    azimuth_index: int
    measurement: FrameMeasurement

    @property
    def n_points(self) -> int:
        return len(self.measurement)

    @property
    def rejected(self) -> dict[str, int]:
        return dict(self.measurement.rejected)

    def to_dict(self) -> dict[str, Any]:
        return {
            "revolution": self.revolution,
            "azimuth_index": self.azimuth_index,
            **self.measurement.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FramePoints:
        return cls(
            int(data["revolution"]), int(data["azimuth_index"]), FrameMeasurement.from_dict(dict(data))
        )


def solve_calibration(images: CalibrationImages, bundle: Bundle) -> tuple[Calibration, dict[str, Any]]:
    """The stereo calibration of a calibration-images file and its JSON report.

    Raises :class:`flapscope.vision.calibration_report.CalibrationError` (a ValueError)
    whose message says what to do when the images cannot give a usable calibration.
    """
    solved = calibrate_stereo_images(images, bundle)
    return solved.calibration, solved.report.to_dict()


PROBE_FRAMES = 8


def probe_frames(frames: Sequence[Frame], azimuths_per_rev: int, *, count: int = PROBE_FRAMES) -> list[Frame]:
    """Up to ``count`` frames to measure the scene from: the first revolution's, spread evenly
    over its azimuths (the blade's depth and size change with azimuth on an oblique rig)."""
    if not frames:
        return []
    ordered = sorted(frames, key=lambda f: (f.revolution, f.azimuth_index))
    first = [f for f in ordered if f.revolution == ordered[0].revolution]
    pool = first if len(first) >= min(count, azimuths_per_rev) else ordered
    if len(pool) <= count:
        return list(pool)
    pick = np.linspace(0, len(pool) - 1, count).round().astype(int)
    return [pool[int(i)] for i in sorted(set(pick.tolist()))]


def measure_scene(
    campaign: Campaign,
    calibration: Calibration,
    pairs: Sequence[tuple[Image, Image]],
    *,
    where: str,
    rig: StereoRig | None = None,
) -> ScenePrior:
    """The scene prior (marker sizes, depths) of a campaign's rig from a few decoded frame pairs.

    ``where`` names the frames (e.g. "8 frames of session '50rpm-col0'"). Raises
    ProcessingError, saying what was tried, when no pair shows a stereo marker pair.
    """
    try:
        return probe_scene(pairs, campaign, calibration, rig=rig, where=where)
    except SceneError as exc:
        raise ProcessingError(str(exc)) from exc


class Measurer:
    """Stage 1 for one campaign, calibration and scene prior: built once, then called per frame.

    ``scene``: what the frames are expected to show (:func:`measure_scene`); ``options``
    override it whole (tests). One of the two is needed: no rig is assumed.
    """

    def __init__(
        self,
        campaign: Campaign,
        calibration: Calibration,
        scene: ScenePrior | None = None,
        *,
        options: MeasureOptions | None = None,
    ) -> None:
        self.campaign = campaign
        self.calibration = calibration
        self.scene = scene
        self.rig = StereoRig.from_calibration(calibration)
        if options is None:
            if scene is None:
                raise ValueError("a Measurer needs the scene prior (measure_scene) or explicit options")
            options = scene.measure_options(self.rig, pitch_mm=layout_pitch_mm(campaign))
        self.options = options

    def measure(
        self, left: Image, right: Image, *, revolution: int, azimuth_index: int, name: str = ""
    ) -> FramePoints:
        """The frame's points; FrameError (``str`` names the frame and why) for a bad frame."""
        where = name or f"revolution {revolution}, azimuth {azimuth_index}"
        if not 0 <= azimuth_index < self.campaign.azimuths_per_rev:
            raise FrameError(
                "azimuth_index",
                f"{where}: azimuth_index {azimuth_index} is outside 0..{self.campaign.azimuths_per_rev - 1}",
            )
        if left.shape != right.shape:
            raise FrameError(
                "pair_size",
                f"{where}: the left image is {left.shape[1]} x {left.shape[0]} but the right "
                f"is {right.shape[1]} x {right.shape[0]}",
            )
        try:
            m = measure_pair(left, right, self.rig, options=self.options)
        except FrameError as exc:
            raise FrameError(exc.reason, f"{where}: {exc}") from exc
        return FramePoints(revolution, azimuth_index, m)

    def measure_bytes(
        self, left: bytes, right: bytes, *, revolution: int, azimuth_index: int, name: str = ""
    ) -> FramePoints:
        """As :meth:`measure` from encoded PNG or TIFF bytes; undecodable images are a FrameError."""
        where = name or f"revolution {revolution}, azimuth {azimuth_index}"
        try:
            li = decode_image(left, f"{where} (left)")
            ri = decode_image(right, f"{where} (right)")
        except ImageError as exc:
            raise FrameError("unreadable", str(exc)) from exc
        return self.measure(li, ri, revolution=revolution, azimuth_index=azimuth_index, name=name)


# ---- stage 2: labelling ----------------------------------------------------------------------


@dataclass(frozen=True)
class Labelled:
    """Stage-1 frames turned into a labelled point table, and what could not be labelled."""

    points: PointTable
    residual_px: np.ndarray[Any, np.dtype[np.float64]]
    unproven: dict[str, int]
    frames_without_ids: int
    # (K, 3, 3) mm^2, rig frame: each point's covariance from the calibration's (systematic),
    # None when the calibration has no covariance or a frame was measured without it.
    cov_calib_mm2: np.ndarray[Any, np.dtype[np.float64]] | None = None


def _blade_markers(campaign: Campaign) -> tuple[int, list[int], float]:
    """The measured blade (the lowest-numbered marked one), its marker ids and marker diameter."""
    blade = min(m.blade for m in campaign.markers)
    specs = [m for m in campaign.markers if m.blade == blade]
    return blade, [m.id for m in specs], float(np.mean([m.diameter_mm for m in specs]))


def _label(
    frames: Sequence[FramePoints],
    campaign: Campaign,
    axis_point: np.ndarray[Any, np.dtype[np.float64]],
    axis_dir: np.ndarray[Any, np.dtype[np.float64]],
    *,
    bias: bool,
    rig: StereoRig | None,
) -> Labelled:
    blade, ids_of_blade, diameter = _blade_markers(campaign)
    valid_ids = set(ids_of_blade)
    rev: list[int] = []
    az: list[int] = []
    mid: list[int] = []
    xyz: list[np.ndarray[Any, np.dtype[np.float64]]] = []
    cov: list[np.ndarray[Any, np.dtype[np.float64]]] = []
    res: list[np.ndarray[Any, np.dtype[np.float64]]] = []
    cal: list[np.ndarray[Any, np.dtype[np.float64]] | None] = []
    unproven: Counter[str] = Counter()
    empty = 0
    for fp in frames:
        m = fp.measurement
        if bias and rig is not None and len(m):
            m = refine_with_bias(m, axis_dir, diameter, rig)
        try:
            a = assign_ids(m.xyz_rig_mm, axis_point, axis_dir, campaign.markers, blade=blade)
        except ValueError:
            unproven["too_many_points"] += len(m)
            empty += 1
            continue
        for k, v in a.unproven.items():
            unproven[k] += v
        keep = a.proven_mask & np.array([int(i) in valid_ids for i in a.ids], dtype=bool)
        if not keep.any():
            empty += 1
            continue
        n = int(keep.sum())
        rev.extend([fp.revolution] * n)
        az.extend([fp.azimuth_index] * n)
        mid.extend(int(i) for i in a.ids[keep])
        xyz.append(m.xyz_rig_mm[keep])
        cov.append(m.cov_mm2[keep])
        res.append(m.residual_px[keep])
        cal.append(None if m.cov_calib_mm2 is None else m.cov_calib_mm2[keep])
    if not xyz:
        raise ProcessingError(
            "no frame has a marker whose radius matches the campaign's layout: check campaign.json "
            "markers[].radius_mm and the calibration"
        )
    table = PointTable(
        revolution=np.array(rev),
        azimuth_index=np.array(az),
        marker_id=np.array(mid),
        xyz_mm=np.concatenate(xyz),
        cov_mm2=np.concatenate(cov),
    )
    cov_calib = None if any(c is None for c in cal) else np.concatenate([c for c in cal if c is not None])
    return Labelled(table, np.concatenate(res), dict(unproven), empty, cov_calib)


# ---- stage 2: reference session ------------------------------------------------------------


@dataclass(frozen=True)
class ReferenceResult:
    """The reference session: the hub frame, the reference heights and lead-lag, its points."""

    label: str
    hub: HubFrame
    heights: ReferenceHeights
    leadlag: LeadLagTable | None
    points_rig: PointTable
    residual_px: np.ndarray[Any, np.dtype[np.float64]]
    counts: dict[str, Any] = field(default_factory=dict)
    # (K,) mm: each point's standard deviation along the shaft from the calibration's
    # covariance (systematic), None without one.
    sigma_z_calib_mm: np.ndarray[Any, np.dtype[np.float64]] | None = None

    def flap_rows(self) -> list[dict[str, Any]]:
        """The reference's own flap table: zero by definition, with the heights' scatter."""
        h = self.heights
        step = 360.0 / self.hub.azimuths_per_rev
        return [
            {
                "azimuth_index": int(h.azimuth_index[i]),
                "azimuth_deg": self.hub.azimuth0_deg + int(h.azimuth_index[i]) * step,
                "marker_id": int(h.marker_id[i]),
                "r_mm": float(h.r_mm[i]),
                "r_over_R": float(h.r_mm[i]) / self.hub.tip_radius_mm,
                "flap_mm": 0.0,
                "flap_std_mm": float(h.z_std_mm[i]),
                "n_used": int(h.n_used[i]),
                "n_rejected": int(h.n_rejected[i]),
            }
            for i in range(h.azimuth_index.size)
        ]

    def points_rows(self) -> list[dict[str, Any]]:
        return _points_rows(self.points_rig, self.hub, self.residual_px, self.sigma_z_calib_mm)

    def summary(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "role": "reference",
            "hub_frame": self.hub.to_dict(),
            **self.counts,
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "hub": self.hub.to_dict(),
            "heights": self.heights.to_dict(),
            "leadlag": None if self.leadlag is None else self.leadlag.to_dict(),
            "points": self.points_rig.to_rows(),
            "residual_px": [float(x) for x in self.residual_px],
            "counts": self.counts,
            "sigma_z_calib_mm": None
            if self.sigma_z_calib_mm is None
            else [float(x) for x in self.sigma_z_calib_mm],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReferenceResult:
        h = data["heights"]
        heights = ReferenceHeights(
            azimuth_index=np.array(h["azimuth_index"], dtype=np.int64),
            marker_id=np.array(h["marker_id"], dtype=np.int64),
            z_mm=np.array(h["z_mm"], dtype=np.float64),
            z_std_mm=np.array(h["z_std_mm"], dtype=np.float64),
            z_se_mm=np.array(h["z_se_mm"], dtype=np.float64),
            z_se_prop_mm=None if h["z_se_prop_mm"] is None else np.array(h["z_se_prop_mm"], dtype=np.float64),
            r_mm=np.array(h["r_mm"], dtype=np.float64),
            n_used=np.array(h["n_used"], dtype=np.int64),
            n_rejected=np.array(h["n_rejected"], dtype=np.int64),
        )
        return cls(
            label=str(data["label"]),
            hub=HubFrame.from_dict(data["hub"]),
            heights=heights,
            leadlag=None if data["leadlag"] is None else _leadlag_from_dict(data["leadlag"]),
            points_rig=PointTable.from_rows(data["points"]),
            residual_px=np.array(data["residual_px"], dtype=np.float64),
            counts=dict(data["counts"]),
            sigma_z_calib_mm=None
            if data.get("sigma_z_calib_mm") is None
            else np.array(data["sigma_z_calib_mm"], dtype=np.float64),
        )


def _leadlag_from_dict(d: Mapping[str, Any]) -> LeadLagTable:
    s = d["samples"]
    return LeadLagTable(
        azimuth_index=np.array(d["azimuth_index"], dtype=np.int64),
        azimuth_deg=np.array(d["azimuth_deg"], dtype=np.float64),
        lag_deg=np.array(d["lag_deg"], dtype=np.float64),
        lag_std_deg=np.array(d["lag_std_deg"], dtype=np.float64),
        n_used=np.array(d["n_used"], dtype=np.int64),
        n_rejected=np.array(d["n_rejected"], dtype=np.int64),
        sample_revolution=np.array(s["revolution"], dtype=np.int64),
        sample_azimuth_index=np.array(s["azimuth_index"], dtype=np.int64),
        sample_lag_deg=np.array(s["lag_deg"], dtype=np.float64),
        sample_used=np.array(s["used"], dtype=bool),
        relative_to_reference=bool(d["relative_to_reference"]),
    )


def _sigma_along(
    axis: np.ndarray[Any, np.dtype[np.float64]], cov: np.ndarray[Any, np.dtype[np.float64]] | None
) -> np.ndarray[Any, np.dtype[np.float64]] | None:
    """(K,) standard deviations along ``axis`` (3,) of (K, 3, 3) covariances, or None."""
    return None if cov is None else np.sqrt(np.maximum(np.einsum("i,kij,j->k", axis, cov, axis), 0.0))


def _points_rows(
    points_rig: PointTable,
    hub: HubFrame,
    residual_px: np.ndarray[Any, np.dtype[np.float64]],
    sigma_z_calib_mm: np.ndarray[Any, np.dtype[np.float64]] | None,
) -> list[dict[str, Any]]:
    xyz_hub = hub.to_hub(points_rig.xyz_mm)
    sz = (
        np.sqrt(np.einsum("i,kij,j->k", hub.axis_rig, points_rig.cov_mm2, hub.axis_rig))
        if points_rig.cov_mm2 is not None
        else np.zeros(len(points_rig))
    )
    return [
        {
            "revolution": int(points_rig.revolution[k]),
            "azimuth_index": int(points_rig.azimuth_index[k]),
            "marker_id": int(points_rig.marker_id[k]),
            "x_mm": float(xyz_hub[k, 0]),
            "y_mm": float(xyz_hub[k, 1]),
            "z_mm": float(xyz_hub[k, 2]),
            "x_rig_mm": float(points_rig.xyz_mm[k, 0]),
            "y_rig_mm": float(points_rig.xyz_mm[k, 1]),
            "z_rig_mm": float(points_rig.xyz_mm[k, 2]),
            "sigma_z_mm": float(sz[k]),
            "sigma_z_calib_mm": None if sigma_z_calib_mm is None else float(sigma_z_calib_mm[k]),
            "residual_px": float(residual_px[k]),
        }
        for k in range(len(points_rig))
    ]


def _frame_counts(frames: Sequence[FramePoints], labelled: Labelled) -> dict[str, Any]:
    rejected: Counter[str] = Counter()
    for fp in frames:
        for k, v in fp.measurement.rejected.items():
            rejected[k] += v
    for k, v in labelled.unproven.items():
        rejected[f"ids:{k}"] += v
    return {
        "frames_measured": len(frames),
        "frames_without_ids": labelled.frames_without_ids,
        "points": len(labelled.points),
        "revolutions": len(set(int(r) for r in labelled.points.revolution)),
        "rejected": dict(sorted(rejected.items())),
    }


def reference_result(
    campaign: Campaign,
    session: Session,
    frames: Sequence[FramePoints],
    *,
    rig: StereoRig | None = None,
    bias: bool = True,
) -> ReferenceResult:
    """The hub frame and reference heights from the reference session's stage-1 frames.

    The shaft axis is first estimated from the blade lines (to label markers), then fitted
    exactly by :func:`flapscope.rotor.hub.build_hub_frame`; markers are labelled again
    against the fitted axis and the hub frame rebuilt. ``rig``: the stereo rig, needed for
    the perspective-bias correction (``bias``).
    """
    if len(frames) < MIN_REFERENCE_FRAMES:
        raise ProcessingError(
            f"reference session {session.label!r}: {len(frames)} usable frame(s); the hub frame needs "
            f"at least {MIN_REFERENCE_FRAMES} azimuths of one revolution (ideally every azimuth)"
        )
    try:
        point, direction = axis_from_blade_lines([f.measurement.xyz_rig_mm for f in frames])
    except FitError as exc:
        raise ProcessingError(f"reference session {session.label!r}: {exc}") from exc
    _blade, ids_of_blade, _ = _blade_markers(campaign)
    rotor = campaign.rotor
    hub: HubFrame | None = None
    labelled: Labelled | None = None
    for _ in range(2):
        labelled = _label(frames, campaign, point, direction, bias=bias, rig=rig)
        try:
            hub = build_hub_frame(
                labelled.points,
                tip_radius_mm=rotor.tip_radius_mm,
                hinge_offset_mm=rotor.hinge_offset_mm,
                azimuths_per_rev=campaign.azimuths_per_rev,
                azimuth0_deg=campaign.azimuth0_deg,
                rotation=rotor.rotation,
                blade_marker_ids=ids_of_blade,
            )
        except FitError as exc:
            raise ProcessingError(
                f"reference session {session.label!r}: the hub frame cannot be built: {exc}"
            ) from exc
        point, direction = hub.origin_rig_mm, hub.axis_rig
    assert hub is not None and labelled is not None
    hub_points = hub.points_to_hub(labelled.points)
    heights = reference_heights(hub_points)
    try:
        ll: LeadLagTable | None = lead_lag(
            hub_points,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
            rotation=rotor.rotation,
            marker_ids=ids_of_blade,
        )
    except FitError:
        ll = None
    counts = _frame_counts(frames, labelled)
    return ReferenceResult(
        session.label,
        hub,
        heights,
        ll,
        labelled.points,
        labelled.residual_px,
        counts,
        _sigma_along(hub.axis_rig, labelled.cov_calib_mm2),
    )


# ---- stage 2: measurement sessions -----------------------------------------------------------


@dataclass(frozen=True)
class SessionResult:
    """A measurement session's results: flap, mode fits, time laws, lead-lag, points."""

    label: str
    flap: FlapResult
    modes: ModeSet
    laws: tuple[dict[str, Any], ...]
    leadlag: LeadLagTable | None
    points_rig: PointTable
    residual_px: np.ndarray[Any, np.dtype[np.float64]]
    hub: HubFrame
    counts: dict[str, Any] = field(default_factory=dict)
    sigma_z_calib_mm: np.ndarray[Any, np.dtype[np.float64]] | None = None  # as ReferenceResult's

    def flap_rows(self) -> list[dict[str, Any]]:
        """The flap table, one dict per azimuth and marker with exactly FLAP_COLUMNS keys."""
        return self.flap.table.to_rows()

    def modes_rows(self) -> list[dict[str, Any]]:
        return [f.to_dict() for f in self.modes.fits]

    def laws_rows(self) -> list[dict[str, Any]]:
        return list(self.laws)

    def leadlag_rows(self) -> list[dict[str, Any]]:
        if self.leadlag is None:
            return []
        t = self.leadlag
        return [
            {
                "azimuth_index": int(t.azimuth_index[i]),
                "azimuth_deg": float(t.azimuth_deg[i]),
                "lag_deg": float(t.lag_deg[i]),
                "lag_std_deg": float(t.lag_std_deg[i]),
                "n_used": int(t.n_used[i]),
                "n_rejected": int(t.n_rejected[i]),
            }
            for i in range(t.azimuth_index.size)
        ]

    def points_rows(self) -> list[dict[str, Any]]:
        return _points_rows(self.points_rig, self.hub, self.residual_px, self.sigma_z_calib_mm)

    def summary(self) -> dict[str, Any]:
        t = self.flap.table
        rms = [f.rms_mm for f in self.modes.fits]
        return {
            "label": self.label,
            "role": "measurement",
            "mode_fit_rms_mm": {"min": min(rms), "max": max(rms)} if rms else None,
            "mode_failures": {str(k): v for k, v in self.modes.failures.items()},
            "flap_mm": {"min": float(t.flap_mm.min()), "max": float(t.flap_mm.max())},
            **self.counts,
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "flap": self.flap_rows(),
            "modes": self.modes.to_dict(),
            "laws": self.laws_rows(),
            "leadlag": None if self.leadlag is None else self.leadlag.to_dict(),
            "flap_table": self.flap.table.to_dict(),
            "summary": self.summary(),
        }


def flap_table_of(result: SessionResult | FlapTable | Mapping[str, Any]) -> FlapTable:
    """The flap table of a live result, a table, or a stored ``SessionResult.to_dict()``."""
    if isinstance(result, FlapTable):
        return result
    if isinstance(result, Mapping):
        return FlapTable.from_dict(result["flap_table"])
    return result.flap.table


def _laws(flap: FlapResult, campaign: Campaign, marker_ids: Sequence[int]) -> tuple[dict[str, Any], ...]:
    out: list[dict[str, Any]] = []
    m = campaign.azimuths_per_rev
    table = flap.table
    for mid in marker_ids:
        sel = table.marker_id == mid
        if not sel.any():
            continue
        entry: dict[str, Any] = {
            "marker_id": int(mid),
            "r_mm": float(table.r_mm[sel].mean()),
            "r_over_R": float(table.r_over_R[sel].mean()),
        }
        try:
            entry["harmonic_fit"] = fit_marker_law(
                flap.samples, mid, azimuths_per_rev=m, azimuth0_deg=campaign.azimuth0_deg
            ).to_dict()
        except FitError as exc:
            entry["harmonic_fit"] = None
            entry["harmonic_failure"] = str(exc)
        try:
            series = marker_series(flap.samples, mid, azimuths_per_rev=m, azimuth0_deg=campaign.azimuth0_deg)
            entry["series"] = series.to_dict()
            entry["spectrum"] = amplitude_spectrum(series.flap_mm, azimuths_per_rev=m).to_dict()
            smoothed = moving_average_3(series.flap_mm)
            entry["paper_fit"] = fit_free_sines(smoothed, azimuths_per_rev=m).to_dict()
        except FitError as exc:
            entry.setdefault("series", None)
            entry.setdefault("spectrum", None)
            entry["paper_fit"] = None
            entry["paper_failure"] = str(exc)
        out.append(entry)
    return tuple(out)


def session_result(
    campaign: Campaign,
    session: Session,
    frames: Sequence[FramePoints],
    reference: ReferenceResult,
    *,
    rig: StereoRig | None = None,
    bias: bool = True,
    order: int = 4,
    n_boot: int = 100,
) -> SessionResult:
    """Flap, mode fits, time laws and lead-lag of a measurement session against the reference."""
    if not frames:
        raise ProcessingError(f"session {session.label!r}: no usable frame")
    hub = reference.hub
    labelled = _label(frames, campaign, hub.origin_rig_mm, hub.axis_rig, bias=bias, rig=rig)
    hub_points = hub.points_to_hub(labelled.points)
    try:
        flap = compute_flap(
            hub_points,
            reference.heights,
            tip_radius_mm=campaign.rotor.tip_radius_mm,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
        )
    except FitError as exc:
        raise ProcessingError(f"session {session.label!r}: {exc}") from exc
    modes = fit_modes(
        flap.table,
        hinge_offset_mm=campaign.rotor.hinge_offset_mm,
        order=order,
        samples=flap.samples,
        n_boot=n_boot,
    )
    _, ids_of_blade, _ = _blade_markers(campaign)
    try:
        ll: LeadLagTable | None = lead_lag(
            hub_points,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
            rotation=campaign.rotor.rotation,
            marker_ids=ids_of_blade,
            reference=reference.leadlag,
        )
    except FitError:
        ll = None
    counts = _frame_counts(frames, labelled)
    counts["missing_reference"] = [list(k) for k in flap.missing_reference]
    coning = coning_warning(
        flap.table, collective_deg=session.collective_deg, rotation=campaign.rotor.rotation
    )
    counts["warnings"] = [coning] if coning else []
    return SessionResult(
        session.label,
        flap,
        modes,
        _laws(flap, campaign, ids_of_blade),
        ll,
        labelled.points,
        labelled.residual_px,
        hub,
        counts,
        _sigma_along(hub.axis_rig, labelled.cov_calib_mm2),
    )


def coning_warning(table: FlapTable, *, collective_deg: float, rotation: str) -> str | None:
    """A warning when flap under positive collective is clearly negative, else None.

    Thrust cones the blades up, and the hub frame's up is fixed by the campaign's rotation
    (seen from +Z): a blade that droops under positive collective most likely means the
    rotation in campaign.json is the wrong way round, which turns the frame upside down.
    Judged on the outer half of the blade (r/R > 0.5), all azimuths: the mean flap must be
    below zero by more than three of its standard errors.
    """
    if collective_deg <= 0.0:
        return None
    outer = table.r_over_R > 0.5
    if int(outer.sum()) < 2:
        return None
    flap = table.flap_mm[outer]
    mean = float(flap.mean())
    se = float(np.sqrt(np.sum(table.flap_se_mm[outer] ** 2))) / flap.size
    if mean < 0.0 and abs(mean) > 3.0 * max(se, 1e-9):
        return (
            f"the blade flaps down (mean {mean:.1f} mm over its outer half) under positive collective "
            f"{collective_deg:g} deg: campaign.json's rotation ({rotation!r}, seen from above the rotor) "
            "may be the wrong way round, which turns the hub frame upside down"
        )
    return None


# ---- campaign: cyclic deltas -----------------------------------------------------------------


def cyclic_results(
    campaign: Campaign,
    results: Sequence[tuple[Session, SessionResult | FlapTable | Mapping[str, Any]]],
    *,
    r_over_R: float = 0.7,
) -> list[dict[str, Any]]:
    """Per cyclic session: its 0-cyclic base, the deltas at ``r_over_R`` and the 1/rev sine fit.

    Deltas per azimuth at r/R (through each session's mode fits, as the paper at 0.7 R)
    with their sine fit d0 sin(psi + d2) + d3, and the same fit per marker. A cyclic
    session without a unique base is listed with the reason instead.
    """
    tables = {s.label: flap_table_of(r) for s, r in results}
    pairing = pair_cyclic_sessions(
        [
            SessionDescriptor(
                label=s.label,
                rotor_speed_rpm=s.rotor_speed_rpm,
                collective_deg=s.collective_deg,
                cyclic_deg=s.cyclic_deg,
                approach=s.collective_approach,
            )
            for s, _ in results
        ]
    )
    hinge = campaign.rotor.hinge_offset_mm
    out: list[dict[str, Any]] = []
    for pair in pairing.pairs:
        cyc = tables[pair.label]
        base = tables[pair.base_label]
        entry: dict[str, Any] = {
            "label": pair.label,
            "base_label": pair.base_label,
            "cyclic_deg": pair.cyclic_deg,
            "r_over_R": r_over_R,
        }
        try:
            series = cyclic_delta_at(cyc, base, hinge_offset_mm=hinge, r_over_R=r_over_R)
            fit = fit_cyclic_sine(series.azimuth_deg, series.delta_mm)
            fitted = fit.evaluate(series.azimuth_deg)
            entry["fit"] = fit.to_dict()
            entry["deltas"] = [
                {
                    "azimuth_index": int(series.azimuth_index[i]),
                    "azimuth_deg": float(series.azimuth_deg[i]),
                    "delta_mm": float(series.delta_mm[i]),
                    "delta_se_mm": float(series.delta_se_mm[i]),
                    "fit_mm": float(fitted[i]),
                }
                for i in range(series.azimuth_index.size)
            ]
        except FitError as exc:
            entry["fit"] = None
            entry["deltas"] = []
            entry["failure"] = str(exc)
        per_marker: list[dict[str, Any]] = []
        try:
            marker_series_ = sorted(cyclic_delta_per_marker(cyc, base).items())
        except FitError:
            marker_series_ = []
        for mid, ds in marker_series_:
            try:
                mfit: dict[str, Any] | None = fit_cyclic_sine(ds.azimuth_deg, ds.delta_mm).to_dict()
            except FitError:
                mfit = None
            per_marker.append({"marker_id": int(mid), "fit": mfit, "series": ds.to_dict()})
        entry["per_marker"] = per_marker
        out.append(entry)
    for label, reason in pairing.unpaired:
        out.append({"label": label, "base_label": None, "failure": reason, "deltas": [], "fit": None})
    return out
