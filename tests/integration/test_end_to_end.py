"""End to end through real processes: a campaign uploaded over HTTP to the API, processed
by a Celery worker, gives the same flap tables as `flapscope process` on the same folder;
a session streamed pair by pair gives the same as the uploaded one; on PostgreSQL + Redis
and on the embedded default (SQLite + filesystem broker).

Same code, same frames, same calibration, the same typed results stored as their to_dict():
every CSV the API serves is byte for byte the file `flapscope process` writes of the same
kind. (The flap tables are also compared as numbers, to 1e-9 mm and 1e-12 relative, where
the streamed session is set against the uploaded one: support.flap_tables.)
The tiny campaign, its zip and `flapscope process`'s tables on it are fixtures of
conftest.py, rendered and processed once per run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from support.flap_tables import ABS_MM, COLUMNS, REL, assert_same_table, parse_flap_csv
from support.platform_checks import check_every_csv_is_the_bytes_of_flapscope_process, upload
from support.stack import Stack

pytestmark = pytest.mark.integration


def api_flap(stack: Stack, session_id: str) -> list[dict[str, Any]]:
    with stack.client() as c:
        r = c.get(f"/api/v1/sessions/{session_id}/flap.csv")
        assert r.status_code == 200
        assert r.text.splitlines()[0] == COLUMNS
        rows = parse_flap_csv(r.text)
        as_json = c.get(f"/api/v1/sessions/{session_id}/flap").json()
    assert_same_table(as_json, rows, "flap as JSON against flap.csv")
    return rows


def check_against_process(stack: Stack, created: dict[str, Any], processed: Path) -> None:
    for s in created["sessions"]:
        want = parse_flap_csv((processed / s["label"] / "flap.csv").read_text())
        assert_same_table(api_flap(stack, s["id"]), want, s["label"])


def test_an_uploaded_campaign_gives_the_flap_tables_of_flapscope_process(
    pg_stack: Stack, campaign_zip: bytes, processed: Path
) -> None:
    created = upload(pg_stack, campaign_zip)
    assert sorted(s["label"] for s in created["sessions"]) == sorted(
        p.name for p in processed.iterdir() if p.is_dir()
    )
    check_against_process(pg_stack, created, processed)
    with pg_stack.client() as c:
        campaign = c.get(f"/api/v1/campaigns/{created['id']}").json()
        assert {s["status"] for s in campaign["sessions"]} == {"succeeded"}
        cyclic = c.get(f"/api/v1/campaigns/{created['id']}/cyclic").json()["cyclic"]
        check_every_csv_is_the_bytes_of_flapscope_process(c, created, processed)
    want = json.loads((processed / "cyclic.json").read_text())["cyclic"]
    assert [(e["label"], e["base_label"]) for e in cyclic] == [(e["label"], e["base_label"]) for e in want]
    for got_e, want_e in zip(cyclic, want, strict=True):
        # The deltas come from the same flap rows: the same numbers to rounding.
        assert [d["delta_mm"] for d in got_e["deltas"]] == pytest.approx(
            [d["delta_mm"] for d in want_e["deltas"]], rel=REL, abs=ABS_MM
        )
        assert [d["delta_se_mm"] for d in got_e["deltas"]] == pytest.approx(
            [d["delta_se_mm"] for d in want_e["deltas"]], rel=REL, abs=ABS_MM
        )
        assert got_e["fit"]["amplitude_mm"] == pytest.approx(want_e["fit"]["amplitude_mm"], rel=1e-9)


def test_a_streamed_session_gives_the_same_table_as_the_uploaded_one(
    pg_stack: Stack, campaign_zip: bytes, tiny_campaign: Path
) -> None:
    created = upload(pg_stack, campaign_zip)
    uploaded = {s["label"]: s["id"] for s in created["sessions"]}
    label = "750rpm-col4-down"
    folder = tiny_campaign / "sessions" / label
    spec = json.loads((folder / "session.json").read_text())
    frames = spec["frames"]
    stream = {**spec, "label": f"{label}-streamed", "frames": []}
    with pg_stack.client() as c:
        r = c.post(f"/api/v1/campaigns/{created['id']}/streams", json=stream, headers=pg_stack.auth)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]

        def put(frame: dict[str, Any]) -> None:
            files = {
                "left": ("left.png", (folder / frame["left"]).read_bytes(), "image/png"),
                "right": ("right.png", (folder / frame["right"]).read_bytes(), "image/png"),
            }
            url = f"/api/v1/sessions/{sid}/frames/{frame['revolution']}/{frame['azimuth_index']}"
            r = c.put(url, files=files, headers=pg_stack.auth)
            assert r.status_code == 202, r.text

        first = [f for f in frames if f["revolution"] == 0]
        rest = [f for f in frames if f["revolution"] != 0]
        for f in reversed(first):  # out of order, as a rig's retries may send them
            put(f)
        put(first[0])  # a repeat of the same pair changes nothing
        # The table grows while the session runs: provisional once revolution 0 is complete.
        deadline = time.monotonic() + 300
        while not c.get(f"/api/v1/sessions/{sid}/flap").json():
            pg_stack.check_alive()
            assert time.monotonic() < deadline, pg_stack.tails()
            time.sleep(0.5)
        assert c.get(f"/api/v1/sessions/{sid}").json()["provisional"] is True
        for f in rest:
            put(f)
        r = c.post(f"/api/v1/sessions/{sid}/close", headers=pg_stack.auth)
        assert r.status_code == 202
        pg_stack.wait_jobs([r.json()["job_id"]])
        s = c.get(f"/api/v1/sessions/{sid}").json()
        assert (s["status"], s["provisional"], s["frames"]["total"]) == ("succeeded", False, len(frames))
    assert_same_table(
        api_flap(pg_stack, sid), api_flap(pg_stack, uploaded[label]), "streamed against uploaded"
    )


def test_the_embedded_default_gives_the_same_tables(
    embedded_stack: Stack, campaign_zip: bytes, processed: Path
) -> None:
    assert embedded_stack.env.get("FLAPSCOPE_DATABASE_URL") is None  # SQLite, filesystem broker
    created = upload(embedded_stack, campaign_zip)
    check_against_process(embedded_stack, created, processed)
    assert (embedded_stack.home / "var" / "flapscope.db").is_file()
    assert (embedded_stack.home / "var" / "broker" / "queue").is_dir()
