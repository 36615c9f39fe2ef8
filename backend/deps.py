"""What routes depend on, declared once: the platform's state and the token checks."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, timedelta
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from backend import tokens
from backend.db import Database
from backend.errors import Unauthorized
from backend.models import utcnow
from backend.settings import Settings
from backend.storage import Storage

_bearer = HTTPBearer(auto_error=False, description="an API token from `flapscope token create NAME`")


@dataclass
class Platform:
    """The database, storage and settings one API process serves from."""

    settings: Settings
    database: Database
    storage: Storage


def get_platform(request: Request) -> Platform:
    platform: Platform = request.app.state.platform
    return platform


PlatformDep = Annotated[Platform, Depends(get_platform)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]

_MISSING = (
    "missing token: this request needs 'Authorization: Bearer <token>'; "
    "create a token with `flapscope token create NAME`"
)


def _check(platform: Platform, credentials: HTTPAuthorizationCredentials | None) -> str:
    if credentials is None or not credentials.credentials:
        raise Unauthorized(_MISSING)
    with platform.database.transaction() as db:
        token = tokens.verify(db, credentials.credentials)
        if token is None:
            raise Unauthorized("token not recognised: it was never issued or has been revoked")
        last = token.last_used_at
        if last is not None and last.tzinfo is None:
            last = last.replace(tzinfo=UTC)  # SQLite gives naive UTC datetimes back
        if last is None or utcnow() - last > timedelta(minutes=1):
            token.last_used_at = utcnow()
        return token.name


def require_write(platform: PlatformDep, credentials: Credentials) -> str:
    """The name of the token that authorises this write; 401 without a valid one."""
    return _check(platform, credentials)


def require_read(platform: PlatformDep, credentials: Credentials) -> str | None:
    """Reads are open unless FLAPSCOPE_READS_NEED_TOKEN; then as for writes."""
    if not platform.settings.reads_need_token:
        return None
    return _check(platform, credentials)


WriteToken = Annotated[str, Depends(require_write)]
ReadToken = Annotated[str | None, Depends(require_read)]
