"""The blade comparisons (issue 13): each session's rotor.json, track, per-blade tables, and the
campaign's tip-path planes. Their CSVs are the generic ``/{kind}.csv`` routes, the same bytes as
`flapscope process` writes (``track.csv``, ``rotor.csv``, ``flap_blades.csv``, ..., ``tpp.csv``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from backend.api.common import CampaignId, SessionId, errors
from backend.deps import Platform, PlatformDep, ReadToken
from backend.rotor_schemas import ROTOR_KIND_MODELS
from backend.services import kinds

router = APIRouter(prefix="/api/v1", tags=["rotor"])
_ERRORS = errors(401, 404, 409)


def _session(platform: Platform, session_id: str, kind: str) -> Any:
    with platform.database.transaction(read_only=True) as db:
        return kinds.session_json(db, session_id, kind)


@router.get(
    "/sessions/{session_id}/rotor",
    response_model=ROTOR_KIND_MODELS["rotor"],
    responses=_ERRORS,
    summary="rotor: the marked blades compared, rotor.json (docs/formats.md): each blade's cone and 1/rev "
    "flap angles, track and lag split with U95, and the tip-path plane",
)
def get_rotor(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "rotor")


@router.get(
    "/sessions/{session_id}/track",
    response_model=ROTOR_KIND_MODELS["track"],
    responses=_ERRORS,
    summary="track: track.csv's rows, one per disk azimuth and blade (the blade at that place on the disk)",
)
def get_track(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "track")


@router.get(
    "/sessions/{session_id}/track_harmonics",
    response_model=ROTOR_KIND_MODELS["track_harmonics"],
    responses=_ERRORS,
    summary="track_harmonics: each blade's split round the disk, harmonic by harmonic, with U95",
)
def get_track_harmonics(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "track_harmonics")


@router.get(
    "/sessions/{session_id}/blades",
    response_model=ROTOR_KIND_MODELS["blades"],
    responses=_ERRORS,
    summary="blades: every marked blade's flap table, mode fits, time laws and lead-lag, and how the blade "
    "lines were told apart",
)
def get_blades(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "blades")


@router.get(
    "/sessions/{session_id}/flap_blades",
    response_model=ROTOR_KIND_MODELS["flap_blades"],
    responses=_ERRORS,
    summary="flap_blades: flap.csv's rows for every marked blade, with the blade",
)
def get_flap_blades(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "flap_blades")


@router.get(
    "/sessions/{session_id}/modes_blades",
    response_model=ROTOR_KIND_MODELS["modes_blades"],
    responses=_ERRORS,
    summary="modes_blades: modes.csv's rows for every marked blade, with the blade",
)
def get_modes_blades(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "modes_blades")


@router.get(
    "/sessions/{session_id}/laws_blades",
    response_model=ROTOR_KIND_MODELS["laws_blades"],
    responses=_ERRORS,
    summary="laws_blades: laws.csv's rows for every marked blade, with the blade",
)
def get_laws_blades(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "laws_blades")


@router.get(
    "/sessions/{session_id}/leadlag_blades",
    response_model=ROTOR_KIND_MODELS["leadlag_blades"],
    responses=_ERRORS,
    summary="leadlag_blades: leadlag.csv's rows for every marked blade, with the blade",
)
def get_leadlag_blades(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _session(platform, session_id, "leadlag_blades")


@router.get(
    "/campaigns/{campaign_id}/tpp",
    response_model=ROTOR_KIND_MODELS["tpp"],
    responses=_ERRORS,
    summary="tpp: each measurement session's tip-path plane against collective and cyclic, and the cyclic "
    "sessions' deltas of it (tpp.json)",
)
def get_tpp(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    with platform.database.transaction(read_only=True) as db:
        return kinds.campaign_json(db, campaign_id, "tpp")
