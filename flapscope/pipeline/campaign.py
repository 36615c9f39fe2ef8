"""Across a campaign's sessions: cyclic-pitch deltas of each cyclic session against its 0-cyclic base,
and the tip-path plane against collective and cyclic."""

from __future__ import annotations

from collections.abc import Sequence

from flapscope.analysis.cyclic import SessionDescriptor
from flapscope.analysis.cyclic_results import DEFAULT_R_OVER_R, CyclicResults, cyclic_campaign
from flapscope.analysis.tpp import TppCampaign, tpp_campaign
from flapscope.analysis.track_tables import RotorResult
from flapscope.formats import Campaign, Session
from flapscope.pipeline.labelling import axis_markers
from flapscope.pipeline.session import SessionResult, axis_table, flap_table_of
from flapscope.rotor.flap import FlapTable

Results = Sequence[tuple[Session, SessionResult | FlapTable]]


def cyclic_deltas(
    campaign: Campaign, results: Results, *, r_over_R: float = DEFAULT_R_OVER_R
) -> CyclicResults:
    """Per cyclic session: its 0-cyclic base, the deltas at ``r_over_R`` and the 1/rev sine fit.

    results: each measurement session with its result or its flap table (as the
    platform stores it). Deltas per azimuth at r/R (through each session's mode
    fits, as the paper at 0.7 R) with their sine fit d0 sin(psi + d2) + d3, and the same
    fit per marker. A cyclic session without a unique base is listed with the reason.
    """
    on_axis = axis_markers(campaign)  # the blade line's flap: markers off the pitch axis pitch too
    return cyclic_campaign(
        {s.label: axis_table(flap_table_of(r), on_axis) for s, r in results},
        [SessionDescriptor.from_session(s) for s, _ in results],
        hinge_offset_mm=campaign.rotor.hinge_offset_mm,
        r_over_R=r_over_R,
    )


def tip_path_planes(results: Sequence[tuple[Session, SessionResult | RotorResult]]) -> TppCampaign:
    """tpp.csv: each measurement session's tip-path plane, and the cyclic sessions' deltas of it.

    results: each session with its result or its rotor result (as the platform stores it);
    a session without a blade comparison is left out.
    """
    pairs = []
    for s, r in results:
        rotor = r if isinstance(r, RotorResult) else r.rotor
        if rotor is not None:
            pairs.append((SessionDescriptor.from_session(s), rotor))
    return tpp_campaign(pairs)
