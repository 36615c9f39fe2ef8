"""What routes depend on, declared once: the platform's state and the token checks."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, timedelta
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from backend import tokens
from backend.db import Database
from backend.errors import ServiceUnavailable, Unauthorized, UnknownParameter
from backend.models import utcnow
from backend.settings import Settings
from backend.storage import Storage

_bearer = HTTPBearer(auto_error=False, description="an API token from `flapscope token create NAME`")


class Probe:
    """A dependency's check (``None``: up, else why not), its answer kept for ``ttl_s`` so that a
    burst of requests asks the broker once."""

    def __init__(self, check: Callable[[], str | None], ttl_s: float = 1.0) -> None:
        self._check = check
        self._ttl_s = ttl_s
        self._lock = threading.Lock()
        self._at = -float("inf")
        self._answer: str | None = None

    def __call__(self) -> str | None:
        with self._lock:
            now = time.monotonic()
            if now - self._at >= self._ttl_s:
                self._answer = self._check()
                self._at = time.monotonic()
            return self._answer


def _always_up() -> str | None:
    return None


@dataclass
class Platform:
    """The database, storage and settings one API process serves from, and its broker's check."""

    settings: Settings
    database: Database
    storage: Storage
    broker_probe: Probe = field(default_factory=lambda: Probe(_always_up))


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

QUEUE_DOWN = (
    "{reason}, so this cannot be queued for the workers; nothing was changed: try again shortly "
    "(GET /api/v1/health says when it is back)"
)


def require_queue(platform: PlatformDep) -> None:
    """503 with Retry-After, before anything is read or kept, when the broker cannot take the
    work this write would queue (rather than a 202 for work that is never done)."""
    reason = platform.broker_probe()
    if reason is not None:
        raise ServiceUnavailable(QUEUE_DOWN.format(reason=reason))


QueueReady = Depends(require_queue)
ReadToken = Annotated[str | None, Depends(require_read)]


def _query_names(dependant: Any) -> set[str]:
    """The query parameters a route declares, its dependencies' included (by their alias)."""
    names = {field.alias for field in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _query_names(sub)
    return names


def declared_query(route: APIRoute) -> tuple[str, ...]:
    """The query parameters ``route`` takes, sorted (a walk of a few dependencies: no cache,
    which could outlive its route)."""
    return tuple(sorted(_query_names(route.dependant)))


def reject_unknown_query(request: Request) -> None:
    """422 for a query parameter the route does not declare: a misspelt filter (``?stauts=``)
    must not silently answer everything."""
    route = request.scope.get("route")
    if not isinstance(route, APIRoute):
        return
    declared = declared_query(route)
    unknown = sorted(set(request.query_params) - set(declared))
    if not unknown:
        return
    takes = f"it takes {', '.join(declared)}" if declared else "it takes no query parameter"
    names = ", ".join(repr(u) for u in unknown)
    raise UnknownParameter(
        f"unknown query parameter{'s' if len(unknown) > 1 else ''} {names} for "
        f"{request.method} {route.path}: {takes}",
        issues=[f"query.{u}: not a parameter of this route" for u in unknown],
    )


NoUnknownQuery = Depends(reject_unknown_query)
