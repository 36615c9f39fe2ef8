"""Writes through the platform seen in the browser: a session zip uploaded through the campaign
page (token field, file input, progress bar, live job) ends processed; a streamed session's
page draws provisional results and then the final ones without a reload."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import httpx
import pytest
from e2e.campaign import STREAMED_FROM, UPLOADED, zip_tree
from e2e.expected import rows_at

pytestmark = pytest.mark.e2e

JOB_TIMEOUT_MS = 240_000  # two cores shared with the worker: a 36-pair session takes well under this


def test_upload_a_session_through_the_page(page: Any, platform: Any, tmp_path: Path) -> None:
    archive = tmp_path / f"{UPLOADED}.zip"
    archive.write_bytes(zip_tree(platform.folder / "sessions" / UPLOADED))
    page.goto(f"/campaigns/{platform.campaign_id}")
    page.page.wait_for_selector("table.sessions")

    # Without a token the page says what is missing instead of sending.
    page.page.set_input_files("#upload-file", str(archive))
    page.page.click("#upload-button")
    assert "API token" in page.page.text_content("#upload-message")

    page.page.fill("#token-input", platform.stack.token)
    page.page.click("text=Save token")
    assert page.page.evaluate("() => localStorage.getItem('flapscope.token')") == platform.stack.token
    page.page.select_option("#upload-kind", "session")
    page.page.click("#upload-button")
    page.page.wait_for_function(
        "() => document.getElementById('upload-status').textContent.startsWith('accepted')", timeout=120_000
    )
    assert page.page.evaluate("() => document.getElementById('upload-progress').value") == 1
    page.screenshot("campaign-upload-accepted")

    # The job's progress row follows it to the end; the sessions table shows it succeeded.
    page.page.wait_for_selector("#jobs .badge-succeeded", timeout=JOB_TIMEOUT_MS)
    page.page.wait_for_function(
        "(label) => [...document.querySelectorAll('table.sessions tbody tr')].some("
        "tr => tr.cells[1].textContent === label && tr.querySelector('.badge-succeeded'))",
        arg=UPLOADED,
        timeout=30_000,
    )
    page.screenshot("campaign-upload-done")
    campaign = platform.get(f"/api/v1/campaigns/{platform.campaign_id}")
    session = next(s for s in campaign["sessions"] if s["label"] == UPLOADED)
    assert session["status"] == "succeeded"

    page.page.click(f"table.sessions a[href='/sessions/{session['id']}']")
    page.page.wait_for_selector("body[data-session-status='succeeded']")
    page.wait_plotted("modes-plot")
    flap = platform.get(f"/api/v1/sessions/{session['id']}/flap")
    az0 = min(r["azimuth_index"] for r in flap)
    rows = sorted(rows_at(flap, azimuth_index=az0), key=lambda r: r["r_over_R"])
    assert page.trace("modes-plot", "measured")["y"] == [r["flap_mm"] for r in rows]


def _frames_by_revolution(folder: Path) -> tuple[dict[str, Any], dict[int, list[dict[str, Any]]]]:
    spec = json.loads((folder / "session.json").read_text())
    by_rev: dict[int, list[dict[str, Any]]] = {}
    for f in spec["frames"]:
        by_rev.setdefault(f["revolution"], []).append(f)
    return spec, by_rev


def test_streamed_session_updates_without_reload(page: Any, platform: Any) -> None:
    folder = platform.folder / "sessions" / STREAMED_FROM
    spec, by_rev = _frames_by_revolution(folder)
    m = spec["azimuths_per_rev"]
    # A provisional fit runs when a revolution is complete: send a complete one first.
    order = sorted(by_rev, key=lambda rev: len(by_rev[rev]) != m)
    assert len(by_rev[order[0]]) == m, "the streamed session needs one complete revolution"
    opened = httpx.post(
        f"{platform.base_url}/api/v1/campaigns/{platform.campaign_id}/streams",
        json={**spec, "label": "stream-col4-up", "frames": []},
        headers=platform.stack.auth,
        timeout=60.0,
    )
    assert opened.status_code == 201, opened.text
    sid = opened.json()["id"]

    page.goto(f"/sessions/{sid}")
    page.page.wait_for_selector("#session-message .message-info")
    assert "No results yet" in page.page.text_content("#session-message")
    assert page.page.is_hidden("#results")
    page.page.evaluate("() => { window.__sameDocument = true; }")
    page.screenshot("session-stream-waiting")

    def send(rev: int) -> None:
        for f in by_rev[rev]:
            files = {
                "left": ("left.png", (folder / f["left"]).read_bytes(), "image/png"),
                "right": ("right.png", (folder / f["right"]).read_bytes(), "image/png"),
            }
            r = httpx.put(
                f"{platform.base_url}/api/v1/sessions/{sid}/frames/{rev}/{f['azimuth_index']}",
                files=files,
                headers=platform.stack.auth,
                timeout=60.0,
            )
            assert r.status_code == 202, r.text

    send(order[0])
    page.page.wait_for_function(
        "() => document.getElementById('session-message').textContent.includes('provisional')",
        timeout=JOB_TIMEOUT_MS,
    )
    first = page.wait_plotted("modes-plot")
    assert page.page.is_visible("#results")
    provisional = platform.get(f"/api/v1/sessions/{sid}/flap")
    assert {r["n_used"] + r["n_rejected"] for r in provisional} == {1}
    page.screenshot("session-stream-provisional")

    for rev in order[1:]:
        send(rev)
    closed = httpx.post(
        f"{platform.base_url}/api/v1/sessions/{sid}/close", headers=platform.stack.auth, timeout=60.0
    )
    assert closed.status_code == 202, closed.text
    page.page.wait_for_selector("body[data-session-status='succeeded']", timeout=JOB_TIMEOUT_MS)
    page.wait_plotted("modes-plot", after=first)
    assert page.page.evaluate("() => window.__sameDocument === true"), "the page reloaded"
    flap = platform.get(f"/api/v1/sessions/{sid}/flap")
    # The final table counts both revolutions where the provisional one had only the first.
    assert max(r["n_used"] + r["n_rejected"] for r in flap) == len(by_rev)
    az0 = min(r["azimuth_index"] for r in flap)
    rows = sorted(rows_at(flap, azimuth_index=az0), key=lambda r: r["r_over_R"])
    assert page.trace("modes-plot", "measured")["y"] == [r["flap_mm"] for r in rows]
    page.screenshot("session-stream-final")
