"""Checks of a running platform against `flapscope process`: an upload, and every CSV byte for byte."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

from flapscope.formats import parse_campaign
from flapscope.pipeline.kinds import TABLE_KINDS
from support.stack import Stack


def upload(stack: Stack, data: bytes) -> dict[str, Any]:
    with stack.client() as c:
        r = c.post(
            "/api/v1/campaigns", content=data, headers={"Content-Type": "application/zip", **stack.auth}
        )
    assert r.status_code == 201, r.text
    created = dict(r.json())
    stack.wait_jobs([s["job_id"] for s in created["sessions"]])
    return created


def check_every_csv_is_the_bytes_of_flapscope_process(
    c: Any, created: dict[str, Any], processed: Path
) -> None:
    """Every CSV the API serves, session by session and for the campaign, byte for byte the file
    `flapscope process` wrote of the same kind (both are csv_text of the same typed result), and
    the campaign's zip holds the same files."""
    compared = []
    for s in created["sessions"]:
        for path in sorted((processed / s["label"]).glob("*.csv")):
            r = c.get(f"/api/v1/sessions/{s['id']}/{path.stem}.csv")
            assert r.status_code == 200, (s["label"], path.name, r.text)
            assert r.content == path.read_bytes(), (
                f"{s['label']}/{path.name} differs from flapscope process's"
            )
            compared.append(f"{s['label']}/{path.name}")
    for path in sorted(processed.glob("*.csv")):
        r = c.get(f"/api/v1/campaigns/{created['id']}/{path.stem}.csv")
        assert r.status_code == 200, (path.name, r.text)
        assert r.content == path.read_bytes(), f"{path.name} differs from flapscope process's"
        compared.append(path.name)
    # Every kind `flapscope process` writes was compared (a measurement session has them all;
    # a kind that needs a marker layout, as torsion, when the campaign's layout has what it needs).
    r = c.get(f"/api/v1/campaigns/{created['id']}")
    assert r.status_code == 200, r.text
    campaign = parse_campaign(r.json()["spec"], "campaign.json")
    files = {p.split("/")[-1] for p in compared}
    assert files == {f"{k.kind}.csv" for k in TABLE_KINDS if k.file is not None and k.applies_to(campaign)}, (
        files
    )
    r = c.get(f"/api/v1/campaigns/{created['id']}/export.zip")
    assert r.status_code == 200
    with zipfile.ZipFile(io.BytesIO(r.content)) as zf:
        # ... and each session's summary.csv, the platform's own (its row of sessions.csv).
        summaries = {f"{s['label']}/summary.csv" for s in created["sessions"]}
        assert {n for n in zf.namelist() if n.endswith(".csv")} == set(compared) | summaries
        for name in compared:
            assert zf.read(name) == (processed / name).read_bytes(), name
