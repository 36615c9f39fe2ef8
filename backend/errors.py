"""Typed errors of the services, each mapped to one HTTP status in one place."""

from __future__ import annotations

from collections.abc import Sequence

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException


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


def _body(detail: str, issues: Sequence[str] = ()) -> dict[str, object]:
    body: dict[str, object] = {"detail": detail}
    if issues:
        body["issues"] = list(issues)
    return body


def install_handlers(app: FastAPI) -> None:
    """Every error leaves as ``{"detail": "..."}`` (plus ``issues`` when there are several)."""

    @app.exception_handler(FlapscopeError)
    async def _flapscope(_request: Request, exc: FlapscopeError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if isinstance(exc, Unauthorized) else None
        return JSONResponse(_body(exc.detail, exc.issues), status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        issues = []
        for e in exc.errors():
            where = ".".join(str(p) for p in e.get("loc", ()) if p != "body")
            issues.append(f"{where}: {e.get('msg', 'invalid')}")
        detail = "invalid request: " + "; ".join(issues)
        return JSONResponse(_body(detail, issues), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse({"detail": str(exc.detail)}, status_code=exc.status_code, headers=exc.headers)
