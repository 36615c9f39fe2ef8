"""A campaign's own results, stored when its sessions change: the cyclic deltas.

``cyclic`` (``CyclicResults.to_dict()``, cyclic.json) is computed from the stored flap tables
of the campaign's succeeded measurement sessions whenever one of them is fitted, reprocessed
or deleted, in the transaction that changes it, and read back as stored: a GET never
computes it. The campaign's row is write-locked first, so that two sessions fitted at once
store the deltas of both (the second waits for the first to commit, then reads it).
"""

from __future__ import annotations

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.states import Role, SessionStatus
from flapscope.formats import parse_campaign
from flapscope.rotor.flap import FlapTable

CYCLIC = "cyclic"


def refresh_cyclic(db: DB, campaign_id: str) -> None:
    """Compute and store the campaign's cyclic deltas from its fitted measurement sessions."""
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
