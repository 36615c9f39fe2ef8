"""A campaign's own results, stored when its sessions change: the cyclic deltas and the tip-path planes.

``cyclic`` (``CyclicResults.to_dict()``, cyclic.json) is computed from the stored flap tables
of the campaign's succeeded measurement sessions, and ``tpp`` (``TppCampaign.to_dict()``,
tpp.json) from their stored rotor results, whenever one of them is fitted, reprocessed or
deleted, in the transaction that changes it, and read back as stored: a GET never
computes them. The campaign's row is write-locked first, so that two sessions fitted at once
store the deltas of both (the second waits for the first to commit, then reads it).
"""

from __future__ import annotations

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.states import Role, SessionStatus
from flapscope.analysis.track_tables import RotorResult
from flapscope.formats import parse_campaign
from flapscope.rotor.flap import FlapTable

CYCLIC = "cyclic"
TPP = "tpp"


def refresh_cyclic(db: DB, campaign_id: str) -> None:
    """Compute and store the campaign's cyclic deltas and tip-path planes from its fitted
    measurement sessions."""
    from backend.services.jobs import session_spec
    from flapscope import pipeline

    campaign = repo.lock_campaign(db, campaign_id)
    if campaign is None:
        return
    db.flush()  # this transaction's own changes (a session just fitted or deleted) count
    sessions = sorted(
        (
            s
            for s in repo.list_sessions(db, campaign.id)
            if s.role == Role.MEASUREMENT and s.status == SessionStatus.SUCCEEDED
        ),
        key=lambda s: s.label,
    )
    flaps = repo.fits_of_kind(db, [s.id for s in sessions], "flap")
    pairs = [
        (session_spec(s, []), FlapTable.from_dict(flaps[s.id].data))
        for s in sessions
        if s.id in flaps and not flaps[s.id].provisional
    ]
    cyclic = pipeline.cyclic_deltas(parse_campaign(campaign.spec, "campaign.json"), pairs)
    repo.set_campaign_result(db, campaign.id, CYCLIC, cyclic.to_dict())
    rotors = repo.fits_of_kind(db, [s.id for s in sessions], "rotor")
    planes = [
        (session_spec(s, []), RotorResult.from_dict(rotors[s.id].data))
        for s in sessions
        if s.id in rotors and not rotors[s.id].provisional
    ]
    repo.set_campaign_result(db, campaign.id, TPP, pipeline.tip_path_planes(planes).to_dict())
