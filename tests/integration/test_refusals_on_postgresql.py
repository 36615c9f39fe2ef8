"""Refusals on the deployment's database: a bad upload to the API on PostgreSQL leaves no
row and no stored file (the unit tests cover every class on SQLite)."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from support.formats import labelled, write_campaign_folder
from support.platform import make_api, zip_folder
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


def test_text_postgresql_cannot_keep_is_refused_before_it_is_written(
    tmp_path: Path, fresh_pg_url: str
) -> None:
    """A NUL (PostgreSQL text refuses it) or a name longer than its String(200) column: 422, not 500."""
    for api in make_api(tmp_path / "home", database_url=fresh_pg_url):
        for name, fragment in (
            ("tunnel\0", "campaign.json: name: contains a NUL character"),
            ("n" * 201, "campaign.json: name: is 201 characters long; at most 200"),
        ):
            root = write_campaign_folder(
                tmp_path / f"c{len(name)}", sessions={"ref": labelled("ref", "reference")}
            )
            for file, field in (("campaign.json", "name"), ("sessions/ref/session.json", "campaign")):
                obj = json.loads((root / file).read_text())
                obj[field] = name
                (root / file).write_text(json.dumps(obj))
            r = api.post_zip("/api/v1/campaigns", zip_folder(root))
            assert r.status_code == 422, r.text
            assert fragment in r.json()["detail"]
        assert counts(fresh_pg_url) == {t: 0 for t in COUNTED}
        assert api.storage_files() == []
