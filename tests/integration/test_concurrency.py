"""Chunks that finish at the same moment on PostgreSQL queue the session's fit exactly once:
the decision is taken under the session's and job's row locks. Six one-frame chunks run
in six threads at once, three times over (a reprocess each round). A reference that fails
while its measurement sessions measure and park, in threads at once, leaves every one of
them failed because of it, none waiting."""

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


def run_concurrently(api: Api, ctx: processing.Context) -> int:
    """Run every recorded task, each batch of them at once in threads, until none is left.
    Returns how many ran."""
    steps = {
        "flapscope.start_session": processing.start_session,
        MEASURE: processing.measure_frames,
        FIT: processing.fit_session,
    }
    ran = 0
    while api.recorder.sent:
        batch = list(api.recorder.sent)
        api.recorder.sent.clear()
        with ThreadPoolExecutor(max_workers=8) as pool:
            list(pool.map(lambda m: steps[m.name](ctx, *m.args), batch))
        ran += len(batch)
    return ran


def test_a_reference_failing_while_its_sessions_measure_and_park_leaves_none_waiting(
    pg_api: Api, tmp_path: Path
) -> None:
    """The reference's failing fit runs at the same moment as its measurement sessions' chunks
    and fits, three times over: every measurement session ends failed because of it, none
    left waiting, and no step deadlocks (all lock the reference first)."""
    ref = labelled("ref", "reference")
    ref["frames"] = [f for f in ref["frames"] if f["revolution"] == 0]  # too few: the fit fails
    labels = ["m1", "m2", "m3", "m4"]
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": ref, **{m: labelled(m) for m in labels}})
    created = pg_api.post_zip("/api/v1/campaigns", zip_folder(root)).json()
    ids = {s["label"]: s["id"] for s in created["sessions"]}
    ctx = processing.Context(pg_api.platform.database, pg_api.platform.storage, pg_api.platform.settings)
    for _round in range(3):
        assert run_concurrently(pg_api, ctx) >= 5 * 2  # a start and a fit each, and the chunks
        ref_session = pg_api.client.get(f"/api/v1/sessions/{ids['ref']}").json()
        assert (ref_session["status"], ref_session["job"]["status"]) == ("failed", "failed")
        for label in labels:
            s = pg_api.client.get(f"/api/v1/sessions/{ids[label]}").json()
            assert (s["status"], s["job"]["status"], s["job"]["reason_code"]) == (
                "failed",
                "failed",
                "reference_failed",
            ), label
            assert s["job"]["error"].startswith(
                "the campaign's reference session 'ref' failed: session 'ref' could not be processed: "
                "ref: the hub frame needs at least 2 revolutions, got 1; "
            )
        # Again from the start: the measurement sessions first (new jobs), then the reference.
        for label in [*labels, "ref"]:
            r = pg_api.client.post(f"/api/v1/sessions/{ids[label]}/reprocess", headers=pg_api.auth)
            assert r.status_code == 202, r.text
