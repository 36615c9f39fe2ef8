"""Refusals on the deployment's database: a bad upload to the API on PostgreSQL leaves no
row and no stored file (the unit tests cover every class on SQLite)."""

from __future__ import annotations

import io
import zipfile

import pytest
from sqlalchemy import create_engine, text
from support.stack import Stack

pytestmark = pytest.mark.integration

COUNTED = ("campaigns", "calibrations", "sessions", "frames", "jobs")


def counts(url: str) -> dict[str, int]:
    engine = create_engine(url)
    try:
        with engine.connect() as c:
            return {t: int(c.execute(text(f"SELECT count(*) FROM {t}")).scalar_one()) for t in COUNTED}
    finally:
        engine.dispose()


def stored(stack: Stack) -> list[str]:
    root = stack.home / "var" / "storage"
    return (
        sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())
        if root.exists()
        else []
    )


def test_bad_uploads_leave_nothing_behind_on_postgresql(pg_stack: Stack, pg_url: str) -> None:
    before_rows, before_files = counts(pg_url), stored(pg_stack)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("campaign.json", json_bytes := b'{"format": "flapscope.campaign/1"}')
        zf.writestr("sessions/a/session.json", json_bytes)
    cases = [
        (b"not a zip", 400, "is not a zip archive"),
        (buf.getvalue(), 422, "campaign.json: name: is required but missing"),
    ]
    with pg_stack.client() as c:
        for body, status, fragment in cases:
            r = c.post(
                "/api/v1/campaigns",
                content=body,
                headers={"Content-Type": "application/zip", **pg_stack.auth},
            )
            assert r.status_code == status, r.text
            assert fragment in r.json()["detail"]
        r = c.post("/api/v1/campaigns", content=buf.getvalue(), headers={"Content-Type": "application/zip"})
        assert r.status_code == 401
    assert counts(pg_url) == before_rows
    assert stored(pg_stack) == before_files
