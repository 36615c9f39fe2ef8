"""Stage 2 for the reference session: the hub frame, the zero of flap and the reference lead-lag."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flapscope.analysis.blade_results import BladeResult, BladeResults, FlapBlades, LeadLagBlades
from flapscope.formats import Campaign, Session
from flapscope.formats.tables import Table
from flapscope.pipeline.errors import ProcessingError
from flapscope.pipeline.frames import FramePoints
from flapscope.pipeline.labelling import (
    Labelled,
    axis_markers,
    frame_counts,
    label_frames,
    sigma_along,
)
from flapscope.rotor.axis import AxisEstimate, joint_axis_sensitivity
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapTable, ReferenceHeights, reference_heights
from flapscope.rotor.hub import HubFrame, build_hub_frame
from flapscope.rotor.leadlag import LeadLagTable, lead_lag
from flapscope.rotor.measured import MeasuredPoints
from flapscope.rotor.points import PointTable
from flapscope.rotor.shaft import axis_from_blade_lines
from flapscope.vision.blade_lines import group_lines
from flapscope.vision.measure import StereoRig

MIN_REFERENCE_FRAMES = 3
Array = np.ndarray[Any, np.dtype[np.float64]]


def hub_jacobian(hub: HubFrame, jac_rig: Array) -> Array:
    """(K, 3, P') rig-frame point sensitivities turned into hub coordinates."""
    return np.asarray(np.einsum("ij,kjp->kip", hub.R_hub_from_rig, jac_rig), dtype=np.float64)


def axis_sensitivity(hub: HubFrame, points_rig: PointTable, jac_rig: Array) -> Array:
    """(3, P') how the hub frame's Z axis turns, in hub coordinates, when the calibration moves
    by one sigma along each direction: the reference's points move by their sensitivities
    (``jac_rig`` (K, 3, P')) and the joint axis fit follows to first order
    (:func:`flapscope.rotor.axis.joint_axis_sensitivity`, on the markers the fit kept).

    The flap's type B part needs it only against the small in-plane offsets between a
    measurement's points and the reference's (a tilt of Z moves both alike), but it is the
    frame the flap is defined in, so it is propagated, not assumed away.
    """
    used = np.isin(points_rig.marker_id, list(hub.residuals))
    axis = AxisEstimate(hub.axis_rig, hub.origin_rig_mm, tuple(sorted(hub.residuals)), hub.method)
    turn = joint_axis_sensitivity(points_rig.select(used), axis, jac_rig[used])
    return np.asarray(hub.R_hub_from_rig @ turn, dtype=np.float64)


@dataclass(frozen=True)
class ReferenceResult:
    """The reference session: the hub frame, the reference heights and lead-lag, its points.

    Its tables: :attr:`flap_table` (flap.csv: flap 0 by definition, with the heights'
    scatter), :attr:`points` (points.csv) and the hub frame's residuals
    (hub_residuals.csv); :meth:`tables` gives them by kind.
    """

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
    # The reference session's commanded pitch (deg): its twist is the zero of elastic twist
    # (flapscope.pipeline.torsion), and a measurement's command counts against it.
    collective_deg: float = 0.0
    cyclic_deg: float = 0.0
    # Several marked blades: marker id to blade, each blade's lead-lag (against its own
    # azimuth; blade 0's is ``leadlag``) and how the blade lines were named. Empty with one.
    blade_of: Mapping[int, int] = field(default_factory=dict)
    blade_leadlag: Mapping[int, LeadLagTable] = field(default_factory=dict)
    naming: Mapping[str, Any] | None = None
    blade_count: int = 1  # the rotor's blades

    @property
    def all_flap_table(self) -> FlapTable:
        """The reference's flap table of every marked blade's markers."""
        return self.heights.flap_table(
            tip_radius_mm=self.hub.tip_radius_mm,
            azimuths_per_rev=self.hub.azimuths_per_rev,
            azimuth0_deg=self.hub.azimuth0_deg,
            hinge_offset_mm=self.hub.hinge_offset_mm,
        )

    def blade_ids(self, blade: int) -> list[int]:
        """The marker ids of ``blade`` the reference has heights of."""
        return sorted({int(m) for m in self.heights.marker_id if self.blade_of.get(int(m), 0) == blade})

    @property
    def blades_seen(self) -> list[int]:
        return sorted({self.blade_of.get(int(m), 0) for m in self.heights.marker_id})

    @property
    def flap_table(self) -> FlapTable:
        """The reference's own flap table (blade 0's markers): zero by definition, with the heights' scatter."""
        table = self.all_flap_table
        if not self.blade_of:
            return table
        return table.select(np.isin(table.marker_id, self.blade_ids(min(self.blades_seen))))

    @property
    def blades(self) -> BladeResults:
        """Every marked blade's flap table (zero) and lead-lag (blades.csv and its views)."""
        table = self.all_flap_table
        out = []
        for b in self.blades_seen:
            ll = self.blade_leadlag.get(b, self.leadlag if b == min(self.blades_seen) else None)
            out.append(BladeResult(b, table.select(np.isin(table.marker_id, self.blade_ids(b))), leadlag=ll))
        return BladeResults(tuple(out), self.blade_count, self.naming)

    @property
    def points(self) -> MeasuredPoints:
        """The session's points in the hub and rig frames (points.csv)."""
        return MeasuredPoints.of(self.points_rig, self.hub, self.residual_px, self.sigma_z_calib_mm)

    def tables(self) -> dict[str, Table]:
        """The session's tables by kind (each kind's CSV is ``<kind>.csv``)."""
        flap = self.flap_table
        blades = self.blades
        return {
            "flap": flap,
            "flap_full": flap.full(),
            "points": self.points,
            "blades": blades,
            "flap_blades": FlapBlades(blades),
            "leadlag_blades": LeadLagBlades(blades),
        }

    def summary(self) -> dict[str, Any]:
        """The session's part of summary.json that the pipeline knows (no frames skipped, no state)."""
        return {
            "label": self.label,
            "role": "reference",
            "hub_frame": self.hub.to_dict(),
            **self.counts,
        }

    def to_dict(self) -> dict[str, Any]:
        """Everything a measurement session needs of the reference, JSON-safe (:meth:`from_dict`)."""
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
            "collective_deg": self.collective_deg,
            "cyclic_deg": self.cyclic_deg,
            "blade_count": self.blade_count,
            # Only with several marked blades (a one-blade reference's JSON is as it was).
            **(
                {
                    "blade_of": [[int(m), int(b)] for m, b in sorted(self.blade_of.items())],
                    "blade_leadlag": [
                        {"blade": int(b), "leadlag": ll.to_dict()}
                        for b, ll in sorted(self.blade_leadlag.items())
                    ],
                    "naming": None if self.naming is None else dict(self.naming),
                }
                if self.blade_of
                else {}
            ),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReferenceResult:
        return cls(
            label=str(data["label"]),
            hub=HubFrame.from_dict(data["hub"]),
            heights=ReferenceHeights.from_dict(data["heights"]),
            leadlag=None if data["leadlag"] is None else LeadLagTable.from_dict(data["leadlag"]),
            points_rig=PointTable.from_rows(data["points"]),
            residual_px=np.array(data["residual_px"], dtype=np.float64),
            counts=dict(data["counts"]),
            sigma_z_calib_mm=None
            if data.get("sigma_z_calib_mm") is None
            else np.array(data["sigma_z_calib_mm"], dtype=np.float64),
            collective_deg=float(data.get("collective_deg", 0.0)),
            cyclic_deg=float(data.get("cyclic_deg", 0.0)),
            blade_of={int(m): int(b) for m, b in data.get("blade_of", [])},
            blade_leadlag={
                int(e["blade"]): LeadLagTable.from_dict(e["leadlag"]) for e in data.get("blade_leadlag", [])
            },
            naming=None if data.get("naming") is None else dict(data["naming"]),
            blade_count=int(data.get("blade_count", 1)),
        )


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
    lines = [line for f in frames for line in group_lines(f.measurement.xyz_rig_mm, f.measurement.group)]
    try:
        point, direction = axis_from_blade_lines(lines)
    except FitError as exc:
        raise ProcessingError(f"reference session {session.label!r}: {exc}") from exc
    ids_of_blade = axis_markers(campaign)  # the blade line: its markers on the pitch axis
    rotor = campaign.rotor
    several = len(campaign.marked_blades) > 1
    blade_of = {m.id: m.blade for m in campaign.markers} if several else {}
    # The origin from every blade's line: its markers on the pitch axis (markers off it pitch).
    axis_of = {m: b for b in campaign.marked_blades for m in axis_markers(campaign, b)} if several else {}
    hub: HubFrame | None = None
    labelled: Labelled | None = None
    x_axis = None
    for _ in range(2):
        labelled = label_frames(
            frames,
            campaign,
            point,
            direction,
            bias=bias,
            rig=rig,
            axis_is_up=hub is not None,
            x_axis=x_axis,
        )
        try:
            hub = build_hub_frame(
                labelled.points,
                tip_radius_mm=rotor.tip_radius_mm,
                hinge_offset_mm=rotor.hinge_offset_mm,
                azimuths_per_rev=campaign.azimuths_per_rev,
                azimuth0_deg=campaign.azimuth0_deg,
                rotation=rotor.rotation,
                blade_marker_ids=ids_of_blade,
                blade_of=axis_of or None,
            )
        except FitError as exc:
            raise ProcessingError(
                f"reference session {session.label!r}: the hub frame cannot be built: {exc}"
            ) from exc
        point, direction = hub.origin_rig_mm, hub.axis_rig
        x_axis = hub.R_hub_from_rig[0]
    assert hub is not None and labelled is not None
    if labelled.naming is not None and labelled.naming.warning:
        hub = replace(hub, warnings=(*hub.warnings, labelled.naming.warning))
    hub_points = hub.points_to_hub(labelled.points)
    jac_hub = axis_factor = None
    if labelled.jac_calib is not None:
        jac_hub = hub_jacobian(hub, labelled.jac_calib)
        axis_factor = axis_sensitivity(hub, labelled.points, labelled.jac_calib)
    heights = reference_heights(
        hub_points, jac_hub=jac_hub, calib_name=labelled.calib_name, axis_factor=axis_factor
    )
    try:
        ll: LeadLagTable | None = lead_lag(
            hub_points,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
            rotation=rotor.rotation,
            marker_ids=ids_of_blade,
            jac_hub=jac_hub,
            calib_name=labelled.calib_name,
        )
    except FitError:
        ll = None
    blade_ll: dict[int, LeadLagTable] = {}
    first = min(campaign.marked_blades)
    for b in campaign.marked_blades if several else ():
        try:
            blade_ll[b] = lead_lag(
                hub_points,
                azimuths_per_rev=campaign.azimuths_per_rev,
                azimuth0_deg=campaign.azimuth0_deg
                + (b - first) % rotor.blade_count * 360.0 / rotor.blade_count,
                rotation=rotor.rotation,
                marker_ids=axis_markers(campaign, b),
            )
        except FitError:
            continue
    return ReferenceResult(
        session.label,
        hub,
        heights,
        ll,
        labelled.points,
        labelled.residual_px,
        frame_counts(frames, labelled),
        sigma_along(hub.axis_rig, labelled.cov_calib_mm2),
        session.collective_deg,
        session.cyclic_deg,
        blade_of=blade_of,
        blade_leadlag=blade_ll,
        naming=None if labelled.naming is None else labelled.naming.to_dict(),
        blade_count=rotor.blade_count,
    )
