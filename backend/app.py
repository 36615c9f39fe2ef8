"""The FastAPI application: its routers, error handlers, health check and dashboard pages."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.responses import JSONResponse
from sqlalchemy import text

from backend.api import campaigns, compare, docs, jobs, pages, resumable, rotor, sessions
from backend.api.common import bound_limits
from backend.db import Database, Sender
from backend.deps import NoUnknownQuery, Platform, PlatformDep, Probe
from backend.errors import DB_UNAVAILABLE, RETRY_AFTER_S, install_handlers
from backend.readshare import ReadShareMiddleware
from backend.requestid import RequestIdMiddleware
from backend.schemas import Health
from backend.settings import Settings, get_settings
from backend.spool import clean_spool
from backend.storage import Storage

DESCRIPTION = """Stereo-vision measurement of rotor blade flap, as a service.

Upload a campaign (or a session) as a zip, or stream a session's frame pairs as the rig
takes them; workers measure and fit them; read back flap tables, mode fits, time laws,
spectra, lead-lag, cyclic deltas and 3D points, as JSON or CSV. Writes need
`Authorization: Bearer <token>` (`flapscope token create NAME`). Errors are
`{"detail": "...", "request_id": "..."}` with a 4xx status (503 with `Retry-After` while the
database or the broker cannot be reached); every answer carries `X-Request-ID`.
"""


def celery_sender(settings: Settings) -> Sender:
    """Send tasks to the Celery broker of ``settings`` (the app is built on first use)."""
    from workers.celery_app import send

    return lambda message: send(settings, message)


def celery_probe(settings: Settings) -> Probe:
    """The Celery broker's check: None while it takes messages, else why not."""
    from workers.broker_state import probe

    return Probe(lambda: probe(settings), ttl_s=1.0)


def create_app(settings: Settings | None = None, *, sender: Sender | None = None) -> FastAPI:
    """The API; ``sender`` replaces the Celery broker (tests record what would be sent: that
    broker is always up)."""
    settings = settings or get_settings()
    database = Database.from_url(
        settings.resolved_database_url, sender or celery_sender(settings), pool_size=settings.db_pool_size
    )
    platform = Platform(
        settings=settings,
        database=database,
        storage=Storage(settings.resolved_storage_url, settings.storage_options),
    )
    if sender is None:
        platform.broker_probe = celery_probe(settings)
    clean_spool(settings.resolved_spool_dir)  # what a process killed mid-upload left behind
    # A bound on every body (JSON included); uploads and pairs have their own, finer limits.
    max_body = max(settings.max_upload_bytes, settings.max_frame_bytes)
    app = FastAPI(
        title="Flapscope",
        version="1",
        description=DESCRIPTION,
        max_body_size=max_body,
        docs_url=None,  # served by backend.api.docs, with no CDN
        redoc_url=None,
    )
    app.state.platform = platform
    if settings.read_share:
        app.add_middleware(ReadShareMiddleware, max_bytes=settings.read_share_max_bytes)
    app.add_middleware(RequestIdMiddleware)  # outside the sharing: every answer names its own request
    install_handlers(app)
    # Every API route refuses a query parameter it does not declare.
    for module in (campaigns, sessions, rotor, jobs, compare, resumable):
        app.include_router(module.router, dependencies=[NoUnknownQuery])

    @app.get(
        "/api/v1/health",
        response_model=Health,
        tags=["health"],
        summary="Liveness, the database and the broker: 503 naming which cannot be reached",
        responses={503: {"model": Health, "description": "the database or the broker cannot be reached"}},
        dependencies=[NoUnknownQuery],
    )
    def health(p: PlatformDep) -> Any:
        down: dict[str, str] = {}
        try:
            with p.database.transaction(read_only=True) as db:
                db.execute(text("SELECT 1"))
        except DB_UNAVAILABLE:
            down["database"] = "the database cannot be reached"
        broker = p.broker_probe()
        if broker is not None:
            down["broker"] = broker
        body = Health(
            status="unavailable" if down else "ok",
            database=p.database.engine.url.get_backend_name(),
            broker=p.settings.resolved_broker_url.split(":")[0],
            down=sorted(down),
            detail="; ".join(down[k] for k in sorted(down)) or None,
        )
        if not down:
            return body
        return JSONResponse(body.model_dump(), status_code=503, headers={"Retry-After": str(RETRY_AFTER_S)})

    def openapi() -> dict[str, Any]:
        # The largest page is a setting: the schema says this process's value (idempotent).
        return bound_limits(FastAPI.openapi(app), settings.max_page_size)

    app.openapi = openapi  # type: ignore[method-assign]
    docs.mount(app)
    pages.mount(app)
    return app
