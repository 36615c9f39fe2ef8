"""Stage 2 for a measurement session: flap, mode fits, time laws and lead-lag against the reference."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flapscope.analysis.blade_results import (
    BladeResult,
    BladeResults,
    FlapBlades,
    LawsBlades,
    LeadLagBlades,
    ModesBlades,
)
from flapscope.analysis.laws import TimeLaws, time_laws
from flapscope.analysis.modes import ModeSet, fit_modes
from flapscope.analysis.track import BladeInput, RotorGeometry
from flapscope.analysis.track_tables import RotorResult, TrackHarmonics, TrackTable, rotor_result
from flapscope.formats import Campaign, Session
from flapscope.formats.tables import Table
from flapscope.pipeline.errors import ProcessingError
from flapscope.pipeline.frames import FramePoints
from flapscope.pipeline.labelling import axis_markers, blade_markers, frame_counts, label_frames, sigma_along
from flapscope.pipeline.reference import ReferenceResult, hub_jacobian
from flapscope.pipeline.torsion import session_torsion
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapResult, FlapTable, compute_flap
from flapscope.rotor.hub import HubFrame
from flapscope.rotor.leadlag import LeadLagTable, lead_lag
from flapscope.rotor.measured import MeasuredPoints
from flapscope.rotor.points import PointTable
from flapscope.rotor.torsion_table import TorsionTable
from flapscope.vision.measure import StereoRig


@dataclass(frozen=True)
class SessionResult:
    """A measurement session's results: flap, mode fits, time laws, lead-lag, points.

    Each is a typed result with its JSON (``to_dict``/``from_dict``) and its table
    (``rows()``): :attr:`flap_table` (flap.csv, and ``flap_table.full()``: flap_full.csv),
    :attr:`modes` (modes.csv), :attr:`laws` (laws.json; laws.csv, and its spectra,
    paper_fits and series tables), :attr:`leadlag` (leadlag.csv), :attr:`points`
    (points.csv), :attr:`torsion` (torsion.csv, when the layout has torsion stations);
    :meth:`tables` gives them by kind.
    """

    label: str
    flap: FlapResult
    modes: ModeSet
    laws: TimeLaws
    leadlag: LeadLagTable | None
    points_rig: PointTable
    residual_px: np.ndarray[Any, np.dtype[np.float64]]
    hub: HubFrame
    counts: dict[str, Any] = field(default_factory=dict)
    sigma_z_calib_mm: np.ndarray[Any, np.dtype[np.float64]] | None = None  # as ReferenceResult's
    # Elastic twist (torsion.csv) when the layout has torsion stations (flapscope.pipeline.torsion).
    torsion: TorsionTable | None = None
    # Every marked blade's own results, and the blades compared (track, cone, tip-path plane).
    blades: BladeResults | None = None
    rotor: RotorResult | None = None

    @property
    def flap_table(self) -> FlapTable:
        return self.flap.table

    @property
    def points(self) -> MeasuredPoints:
        """The session's points in the hub and rig frames (points.csv)."""
        return MeasuredPoints.of(self.points_rig, self.hub, self.residual_px, self.sigma_z_calib_mm)

    def tables(self) -> dict[str, Table]:
        """The session's tables by kind (each kind's CSV is ``<kind>.csv``); lead-lag empty without one."""
        return {
            "flap": self.flap.table,
            "flap_full": self.flap.table.full(),
            "points": self.points,
            "modes": self.modes,
            "laws": self.laws,
            "spectrum": self.laws.spectra(),
            "paper_fit": self.laws.paper_fits(),
            "series": self.laws.series(),
            "leadlag": LeadLagTable.empty() if self.leadlag is None else self.leadlag,
            **({} if self.torsion is None else {"torsion": self.torsion}),
            **(
                {}
                if self.blades is None
                else {
                    "blades": self.blades,
                    "flap_blades": FlapBlades(self.blades),
                    "modes_blades": ModesBlades(self.blades),
                    "laws_blades": LawsBlades(self.blades),
                    "leadlag_blades": LeadLagBlades(self.blades),
                }
            ),
            **(
                {}
                if self.rotor is None
                else {
                    "rotor": self.rotor,
                    "track": TrackTable(self.rotor),
                    "track_harmonics": TrackHarmonics(self.rotor),
                }
            ),
        }

    def summary(self) -> dict[str, Any]:
        """The session's part of summary.json that the pipeline knows (no frames skipped, no state)."""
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


def axis_table(table: FlapTable, on_axis: list[int]) -> FlapTable:
    """The rows of ``table`` of markers on the pitch axis (the table itself when all are)."""
    keep = np.isin(table.marker_id, on_axis)
    return table if keep.all() else table.select(keep)


def flap_table_of(result: SessionResult | FlapTable) -> FlapTable:
    """The flap table of a live result, or the table itself (as the platform stores it)."""
    if isinstance(result, FlapTable):
        return result
    return result.flap.table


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
    paper_fit: bool = True,
    station_r_over_R: float | None = None,
    reference_blade: int | None = None,
) -> SessionResult:
    """Flap, mode fits, time laws and lead-lag of a measurement session against the reference;
    with them every marked blade's own and the blades compared at the station
    ``station_r_over_R`` against ``reference_blade`` (None: campaign.json ``track``'s, or
    0.95 R against the blades' mean).

    ``n_boot``: bootstrap resamples of each mode fit (0: none); ``paper_fit``: make the
    paper's free-sine fit of each marker too (:func:`flapscope.analysis.laws.time_laws`).
    """
    if not frames:
        raise ProcessingError(f"session {session.label!r}: no usable frame")
    hub = reference.hub
    labelled = label_frames(
        frames,
        campaign,
        hub.origin_rig_mm,
        hub.axis_rig,
        bias=bias,
        rig=rig,
        axis_is_up=True,
        x_axis=hub.R_hub_from_rig[0],
    )
    hub_points = hub.points_to_hub(labelled.points)
    jac_hub = None if labelled.jac_calib is None else hub_jacobian(hub, labelled.jac_calib)
    try:
        all_flap = compute_flap(
            hub_points,
            reference.heights,
            tip_radius_mm=campaign.rotor.tip_radius_mm,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
            jac_hub=jac_hub,
            calib_name=labelled.calib_name,
            hinge_offset_mm=campaign.rotor.hinge_offset_mm,
        )
    except FitError as exc:
        raise ProcessingError(f"session {session.label!r}: {exc}") from exc
    blade, ids_of_blade, _ = blade_markers(campaign)
    several = len(campaign.marked_blades) > 1
    flap = all_flap.of_markers(ids_of_blade) if several else all_flap
    if len(flap.table) == 0:
        raise ProcessingError(f"session {session.label!r}: no marker of blade {blade} was measured")
    # The flap mode is the pitch axis's: markers off it move with the pitch, not only the flap.
    on_axis = axis_markers(campaign)
    modes = fit_modes(
        axis_table(flap.table, on_axis),
        hinge_offset_mm=campaign.rotor.hinge_offset_mm,
        order=order,
        samples=flap.samples.select(np.isin(flap.samples.marker_id, on_axis)),
        n_boot=n_boot,
    )
    try:
        ll: LeadLagTable | None = lead_lag(
            hub_points,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
            rotation=campaign.rotor.rotation,
            marker_ids=on_axis,
            reference=reference.leadlag,
            jac_hub=jac_hub,
            calib_name=labelled.calib_name,
        )
    except FitError:
        ll = None
    counts = frame_counts(frames, labelled)
    counts["missing_reference"] = [list(k) for k in flap.missing_reference]
    coning = coning_warning(
        flap.table, collective_deg=session.collective_deg, rotation=campaign.rotor.rotation
    )
    counts["warnings"] = [coning] if coning else []
    if labelled.naming is not None and labelled.naming.warning:
        counts["warnings"].append(labelled.naming.warning)
    laws = time_laws(
        flap,
        ids_of_blade,
        azimuths_per_rev=campaign.azimuths_per_rev,
        azimuth0_deg=campaign.azimuth0_deg,
        paper_fit=paper_fit,
    )
    torsion, torsion_warning = session_torsion(campaign, session, hub_points, reference, blade=blade)
    if torsion_warning:
        counts["warnings"].append(torsion_warning)
    first = BladeResult(blade, flap.table, modes, laws, ll)
    blade_results = [first]
    if several:
        blade_results += [
            _blade_result(campaign, b, all_flap, hub_points, reference, order=order, n_boot=n_boot)
            for b in campaign.marked_blades[1:]
        ]
    blades = BladeResults(
        tuple(blade_results),
        campaign.rotor.blade_count,
        None if labelled.naming is None else labelled.naming.to_dict(),
    )
    rotor = _rotor(
        campaign, blades, all_flap, station_r_over_R=station_r_over_R, reference_blade=reference_blade
    )
    return SessionResult(
        session.label,
        flap,
        modes,
        laws,
        ll,
        labelled.points,
        labelled.residual_px,
        hub,
        counts,
        sigma_along(hub.axis_rig, labelled.cov_calib_mm2),
        torsion,
        blades,
        rotor,
    )


def _blade_result(
    campaign: Campaign,
    blade: int,
    all_flap: FlapResult,
    hub_points: PointTable,
    reference: ReferenceResult,
    *,
    order: int,
    n_boot: int,
) -> BladeResult:
    """One more marked blade's flap, mode fits, time laws (against its own azimuth) and lead-lag."""
    ids = [m.id for m in campaign.markers if m.blade == blade]
    on_axis = axis_markers(campaign, blade)  # as blade 0's: the pitch axis's flap and lead-lag
    flap = all_flap.of_markers(ids)
    offset = (
        (blade - min(campaign.marked_blades))
        % campaign.rotor.blade_count
        * 360.0
        / campaign.rotor.blade_count
    )
    psi0 = campaign.azimuth0_deg + offset
    if len(flap.table) == 0:
        return BladeResult(blade, flap.table)
    modes = fit_modes(
        axis_table(flap.table, on_axis),
        hinge_offset_mm=campaign.rotor.hinge_offset_mm,
        order=order,
        samples=flap.samples.select(np.isin(flap.samples.marker_id, on_axis)),
        n_boot=n_boot,
    )
    laws = time_laws(flap, ids, azimuths_per_rev=campaign.azimuths_per_rev, azimuth0_deg=psi0)
    try:
        ll: LeadLagTable | None = lead_lag(
            hub_points,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=psi0,
            rotation=campaign.rotor.rotation,
            marker_ids=on_axis,
            reference=reference.blade_leadlag.get(blade),
        )
    except FitError:
        ll = None
    return BladeResult(blade, flap.table, modes, laws, ll)


def _rotor(
    campaign: Campaign,
    blades: BladeResults,
    all_flap: FlapResult,
    *,
    station_r_over_R: float | None,
    reference_blade: int | None,
) -> RotorResult | None:
    """The blades compared (None when no blade has a mode fit)."""
    settings = campaign.track_settings
    station = settings.station_r_over_R if station_r_over_R is None else station_r_over_R
    ref = settings.reference_blade if reference_blade is None else reference_blade
    rotor = campaign.rotor
    geo = RotorGeometry(
        rotor.tip_radius_mm,
        rotor.hinge_offset_mm,
        rotor.blade_count,
        campaign.azimuths_per_rev,
        campaign.azimuth0_deg,
        first_blade=min(campaign.marked_blades),
    )
    inputs = []
    for r in blades.blades:
        if r.modes is None or not r.modes.fits:
            continue
        # The pitch axis's markers, as the blade's mode fits (markers off it pitch too).
        on_axis = set(axis_markers(campaign, r.blade))
        ids = [int(m) for m in np.unique(r.flap.marker_id) if int(m) in on_axis]
        inputs.append(BladeInput(r.blade, r.modes, all_flap.of_markers(ids).samples, r.leadlag))
    if not inputs:
        return None
    marked = {r.blade for r in inputs}
    return rotor_result(inputs, geo, station_r_over_R=station, reference_blade=ref if ref in marked else None)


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
