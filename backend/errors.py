"""Typed errors of the services, each mapped to one HTTP status in one place.

Every error leaves as JSON ``{"detail", "request_id"}`` (plus ``issues``): the detail names what
the client sent, never a server path or an exception's class (those go to the log, on a line
that carries the same request id). A database that cannot be reached is a 503 with
``Retry-After``; anything unexpected a 500 that says only where to look.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from backend import requestid
from backend.cancel import Cancelled

log = logging.getLogger(__name__)

MAX_ISSUES = 50  # an error lists at most this many problems, then says how many more there were
RETRY_AFTER_S = 5


class FlapscopeError(Exception):
    """An error a client can act on: ``str(exc)`` says what is wrong and what to do."""

    status_code = 400

    def __init__(self, detail: str, *, issues: Sequence[str] = ()) -> None:
        super().__init__(detail)
        self.detail = detail
        self.issues = list(issues)


class BadUpload(FlapscopeError):
    """A body that is not what the route takes (not a zip, unsafe entries, a bad image)."""

    status_code = 400


class UploadTooLarge(FlapscopeError):
    status_code = 413


class InvalidContent(FlapscopeError):
    """Well-formed input that fails the interchange formats or their checks."""

    status_code = 422


class UnknownParameter(InvalidContent):
    """A query parameter the route does not take (a misspelt filter must not match everything)."""


class NotFound(FlapscopeError):
    status_code = 404


class Conflict(FlapscopeError):
    """A request that does not fit the current state (a second reference, a closed stream)."""

    status_code = 409


class Unauthorized(FlapscopeError):
    status_code = 401


class UnsupportedMediaType(FlapscopeError):
    status_code = 415


class ServiceUnavailable(FlapscopeError):
    """The database or the broker cannot be reached: nothing was done; try again later."""

    status_code = 503

    def __init__(self, detail: str, *, retry_after_s: int = RETRY_AFTER_S) -> None:
        super().__init__(detail)
        self.retry_after_s = retry_after_s


FASTAPI_BODY_PARSE_DETAIL = "There was an error parsing the body"


def printable(text: str) -> str:
    """``text`` as JSON can carry it: lone surrogates (which UTF-8 cannot encode) escaped."""
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def capped(issues: Sequence[str], limit: int = MAX_ISSUES) -> list[str]:
    """The first ``limit`` issues, and a last one saying how many more there were."""
    shown = list(issues[:limit])
    if len(issues) > limit:
        shown.append(f"... and {len(issues) - limit} more problem(s) not listed")
    return shown


def _rid(request: Request) -> str:
    # The request's own (the middleware keeps it in the scope): the context variable is already
    # reset when Starlette's outermost middleware hands an unexpected error to its handler.
    rid = request.scope.get("state", {}).get("request_id")
    return rid if isinstance(rid, str) else requestid.current()


def _body(request: Request, detail: str, issues: Sequence[str] = ()) -> dict[str, object]:
    body: dict[str, object] = {"detail": printable(detail), "request_id": _rid(request)}
    if issues:
        body["issues"] = [printable(i) for i in capped(issues)]
    return body


def _answer(
    request: Request, status: int, detail: str, issues: Sequence[str] = (), **headers: str
) -> JSONResponse:
    level = logging.WARNING if status >= 500 else logging.INFO
    log.log(level, "%s %s answered %d: %s", request.method, request.url.path, status, printable(detail)[:500])
    return JSONResponse(_body(request, detail, issues), status_code=status, headers=headers or None)


# Database errors that mean "not reachable now", as opposed to a query that is wrong.
DB_UNAVAILABLE: tuple[type[BaseException], ...] = (
    sa_exc.OperationalError,
    sa_exc.InterfaceError,
    sa_exc.DisconnectionError,
    sa_exc.TimeoutError,
)
DB_UNAVAILABLE_DETAIL = "the database cannot be reached just now; nothing was changed: try again shortly"


def install_handlers(app: FastAPI) -> None:
    """Every error leaves as ``{"detail", "request_id"}`` (plus ``issues`` when there are several)."""

    @app.exception_handler(FlapscopeError)
    async def _flapscope(request: Request, exc: FlapscopeError) -> JSONResponse:
        headers: dict[str, str] = {}
        if isinstance(exc, Unauthorized):
            headers["WWW-Authenticate"] = "Bearer"
        if isinstance(exc, ServiceUnavailable):
            headers["Retry-After"] = str(exc.retry_after_s)
        return _answer(request, exc.status_code, exc.detail, exc.issues, **headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        issues = []
        for e in exc.errors():
            loc = tuple(e.get("loc", ()))
            if e.get("type") == "json_invalid":
                where = f"body (at character {loc[-1]})" if len(loc) > 1 else "body"
            else:
                where = ".".join(str(p) for p in loc if p != "body") or "body"
            issues.append(f"{where}: {e.get('msg', 'invalid')}")
        detail = "invalid request: " + "; ".join(capped(issues, 10))
        return _answer(request, 422, detail, issues)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and exc.detail == FASTAPI_BODY_PARSE_DETAIL:
            # FastAPI answers a body it cannot decode at all (not UTF-8, say) with a bare 400, while
            # JSON it decodes but cannot parse is a 422: both are the same fault of the client's.
            return _answer(request, 422, "invalid request: the body is not JSON text in UTF-8")
        return _answer(request, exc.status_code, str(exc.detail), **dict(exc.headers or {}))

    async def _database(request: Request, exc: Exception) -> JSONResponse:
        log.warning("%s %s: the database is unavailable: %s", request.method, request.url.path, exc)
        return _answer(request, 503, DB_UNAVAILABLE_DETAIL, **{"Retry-After": str(RETRY_AFTER_S)})

    for cls in DB_UNAVAILABLE:
        app.add_exception_handler(cls, _database)

    @app.exception_handler(sa_exc.IntegrityError)
    async def _integrity(request: Request, exc: sa_exc.IntegrityError) -> JSONResponse:
        # Two writes raced past the same check (a label, a frame slot): the loser is told to look again.
        log.info("%s %s: integrity error: %s", request.method, request.url.path, exc)
        return _answer(
            request,
            409,
            "the request conflicts with a change made at the same time; read the current state and try again",
        )

    async def _gone(request: Request, exc: Exception) -> JSONResponse:
        # Nobody reads this answer: the client left (or the server is stopping) and the work was given up.
        log.info("%s %s: given up: %s", request.method, request.url.path, exc or "the client left")
        return JSONResponse(
            _body(request, "the request was given up: the client left or the server is stopping"),
            status_code=499,
        )

    app.add_exception_handler(Cancelled, _gone)
    app.add_exception_handler(ClientDisconnect, _gone)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        rid = _rid(request)
        log.error(
            "%s %s failed unexpectedly (request %s)",
            request.method,
            request.url.path,
            rid,
            exc_info=exc,
            extra={"request_id": rid},
        )
        detail = f"internal error: the server could not answer this request; its log has the cause under request id {rid}"
        return JSONResponse(_body(request, detail), status_code=500, headers={requestid.HEADER: rid})
