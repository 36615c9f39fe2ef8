"""Chunks that finish at the same moment on PostgreSQL queue the session's fit exactly once:
the decision is taken under the session's and job's row locks. Six one-frame chunks run
in six threads at once, three times over (a reprocess each round)."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, install_fake_pipeline, make_api, zip_folder

from backend.services import processing

pytestmark = pytest.mark.integration

MEASURE, FIT = "flapscope.measure_frames", "flapscope.fit_session"


@pytest.fixture
def pg_api(tmp_path: Path, fresh_pg_url: str, monkeypatch: pytest.MonkeyPatch) -> Iterator[Api]:
    for _fake in install_fake_pipeline(monkeypatch):
        yield from make_api(tmp_path / "home", database_url=fresh_pg_url, chunk_frames=1)


def test_chunks_finishing_together_queue_the_fit_once(pg_api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    created = pg_api.post_zip("/api/v1/campaigns", zip_folder(root)).json()
    sid = created["sessions"][0]["id"]
    ctx = processing.Context(pg_api.platform.database, pg_api.platform.storage, pg_api.platform.settings)
    for _round in range(3):
        drain(pg_api, limit=1)  # start_session: one chunk per frame
        chunks = list(pg_api.recorder.sent)
        pg_api.recorder.sent.clear()
        assert [m.name for m in chunks] == [MEASURE] * 6

        def run(message: Any) -> None:
            processing.measure_frames(ctx, *message.args)

        with ThreadPoolExecutor(max_workers=6) as pool:
            list(pool.map(run, chunks))
        assert [m.name for m in pg_api.recorder.sent] == [FIT]
        drain(pg_api)
        s = pg_api.client.get(f"/api/v1/sessions/{sid}").json()
        assert (s["status"], s["frames"]["measured"]) == ("succeeded", 6)
        r = pg_api.client.post(f"/api/v1/sessions/{sid}/reprocess", headers=pg_api.auth)
        assert r.status_code == 202
