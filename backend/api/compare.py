"""Comparison of sessions from any campaigns."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.api.common import errors, join_ids
from backend.deps import PlatformDep, ReadToken
from backend.schemas import CompareOut
from backend.services import results

router = APIRouter(prefix="/api/v1", tags=["compare"])


@router.get(
    "/compare",
    response_model=CompareOut,
    responses=errors(401, 404, 422),
    summary="Sessions side by side (any campaigns): state, flap, modes, laws, summary; with diff=true, "
    "the first minus each other with combined U95",
)
def compare(
    platform: PlatformDep,
    _token: ReadToken,
    sessions: Annotated[list[str], Query(description="session ids, comma separated or repeated")],
    diff: Annotated[
        bool,
        Query(
            description="also give A - B (A the first session, B each other) for flap, harmonics and cyclic "
            "deltas, each difference with its combined U95 and whether it is beyond the noise"
        ),
    ] = False,
) -> CompareOut:
    with platform.database.transaction(read_only=True) as db:
        return results.compare(db, join_ids(sessions), diff=diff)
