"""The FastAPI application: its routers, error handlers, health check and dashboard pages."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from sqlalchemy import text

from backend.api import campaigns, compare, docs, jobs, pages, rotor, sessions
from backend.api.common import bound_limits
from backend.db import Database, Sender
from backend.deps import NoUnknownQuery, Platform, PlatformDep
from backend.errors import install_handlers
from backend.schemas import Health
from backend.settings import Settings, get_settings
from backend.storage import Storage

DESCRIPTION = """Stereo-vision measurement of rotor blade flap, as a service.

Upload a campaign (or a session) as a zip, or stream a session's frame pairs as the rig
takes them; workers measure and fit them; read back flap tables, mode fits, time laws,
spectra, lead-lag, cyclic deltas and 3D points, as JSON or CSV. Writes need
`Authorization: Bearer <token>` (`flapscope token create NAME`). Errors are
`{"detail": "..."}` with a 4xx status.
"""


def celery_sender(settings: Settings) -> Sender:
    """Send tasks to the Celery broker of ``settings`` (the app is built on first use)."""
    from workers.celery_app import send

    return lambda message: send(settings, message)


def create_app(settings: Settings | None = None, *, sender: Sender | None = None) -> FastAPI:
    """The API; ``sender`` replaces the Celery broker (tests record what would be sent)."""
    settings = settings or get_settings()
    database = Database.from_url(settings.resolved_database_url, sender or celery_sender(settings))
    platform = Platform(settings=settings, database=database, storage=Storage(settings.resolved_storage_url))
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
    install_handlers(app)
    # Every API route refuses a query parameter it does not declare.
    for module in (campaigns, sessions, rotor, jobs, compare):
        app.include_router(module.router, dependencies=[NoUnknownQuery])

    @app.get(
        "/api/v1/health",
        response_model=Health,
        tags=["health"],
        summary="Liveness and the database",
        dependencies=[NoUnknownQuery],
    )
    def health(p: PlatformDep) -> Health:
        with p.database.transaction(read_only=True) as db:
            db.execute(text("SELECT 1"))
        return Health(
            status="ok",
            database=p.database.engine.url.get_backend_name(),
            broker=p.settings.resolved_broker_url.split(":")[0],
        )

    def openapi() -> dict[str, Any]:
        # The largest page is a setting: the schema says this process's value (idempotent).
        return bound_limits(FastAPI.openapi(app), settings.max_page_size)

    app.openapi = openapi  # type: ignore[method-assign]
    docs.mount(app)
    pages.mount(app)
    return app
