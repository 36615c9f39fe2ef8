"""Stage 2 for a measurement session whose layout has torsion stations: its elastic twist.

The sections of the session and of the reference (from the reference's labelled points in
the hub frame) give :class:`flapscope.rotor.torsion_table.TorsionTable` (torsion.csv); a
layout without stations has none. Kept apart from :mod:`flapscope.pipeline.session` so that
the flap stages read as before.
"""

from __future__ import annotations

from flapscope.formats import Campaign, Session
from flapscope.pipeline.reference import ReferenceResult
from flapscope.rotor.errors import FitError
from flapscope.rotor.points import PointTable
from flapscope.rotor.torsion import SectionSamples, section_samples
from flapscope.rotor.torsion_layout import torsion_stations
from flapscope.rotor.torsion_table import CommandedPitch, TorsionTable, torsion_table


def session_torsion(
    campaign: Campaign, session: Session, points_hub: PointTable, reference: ReferenceResult, *, blade: int
) -> tuple[TorsionTable | None, str | None]:
    """The session's twist of ``blade`` (hub-frame points), or None and why (a warning for the summary).

    (None, None) when the layout has no torsion station on the blade.
    """
    stations = torsion_stations(campaign.markers, blade=blade)
    if not stations:
        return None, None
    axis_ids = [m.id for m in campaign.markers if m.blade == blade and m.chord_mm == 0.0]

    def sections(points: PointTable) -> SectionSamples:
        return section_samples(
            points,
            stations,
            rotation=campaign.rotor.rotation,
            hinge_offset_mm=campaign.rotor.hinge_offset_mm,
            axis_marker_ids=axis_ids,
        )

    measured = sections(points_hub)
    ref = sections(reference.hub.points_to_hub(reference.points_rig))
    try:
        table = torsion_table(
            measured,
            ref,
            stations,
            commanded=CommandedPitch(session.collective_deg, session.cyclic_deg),
            reference_commanded=CommandedPitch(reference.collective_deg, reference.cyclic_deg),
            tip_radius_mm=campaign.rotor.tip_radius_mm,
            hinge_offset_mm=campaign.rotor.hinge_offset_mm,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
        )
    except FitError as exc:
        return None, f"no torsion: {exc} (the layout has {len(stations)} torsion station(s))"
    return table, None
