"""The live view of a streamed session in the browser: `flapscope stream`'s function measures
the e2e campaign's 750rpm-col4-up frames from their folder (the acquisition layout, every file
complete) and posts them to a new open stream while its page is open; without a reload the
page draws each revolution fitted alone as the API serves it (the tip-flap traces are the
API's tip flap of the first marked blade, the cone trace its cones). Closed, the last
revolution (a pair short: the campaign drops a pair now and then) is fitted and drawn too,
and the page says the stream is closed."""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
import pytest
from e2e.campaign import STREAMED_FROM

from backend.stream_client import folder_pairs, stream
from backend.upload_client import Client

pytestmark = pytest.mark.e2e


def test_the_live_view_draws_each_revolution_as_it_is_fitted(page: Any, platform: Any) -> None:
    folder = platform.folder / "sessions" / STREAMED_FROM
    spec = json.loads((folder / "session.json").read_text())
    revolutions = len({f["revolution"] for f in spec["frames"]})
    opened = httpx.post(
        f"{platform.base_url}/api/v1/campaigns/{platform.campaign_id}/streams",
        json={**spec, "label": f"{STREAMED_FROM}-live", "frames": []},
        headers=platform.stack.auth,
        timeout=60.0,
    )
    assert opened.status_code == 201, opened.text
    sid = opened.json()["id"]
    page.goto(f"/sessions/{sid}")
    page.page.wait_for_selector("#live-section:not([hidden])")
    assert "Waiting" in page.page.text_content("#live-status")

    client = Client(platform.base_url, platform.stack.token, backoff_s=0.2)
    pairs = folder_pairs(folder, idle_s=0.5, settle_s=0.1)
    report = stream(pairs, client, sid, platform.campaign_id, workers=1, close=False)
    assert report.pairs == len(spec["frames"]) and report.failed == 0

    def wait_revolutions(n: int) -> None:
        try:
            page.page.wait_for_function(
                "(n) => Number(document.getElementById('live-section').dataset.revolutions) >= n",
                arg=n,
                timeout=120_000,
            )
        except Exception as exc:
            view = platform.get(f"/api/v1/sessions/{sid}/live")
            status = page.page.text_content("#live-status")
            raise AssertionError(f"{status!r}; the API: {json.dumps(view)[:2000]}") from exc

    # While it streams: the first revolution drawn (the last may wait for the close, a pair short).
    wait_revolutions(1)
    page.wait_plotted("live-tip-plot")
    assert "closed" not in page.page.text_content("#live-status")
    r = httpx.post(
        f"{platform.base_url}/api/v1/sessions/{sid}/close", headers=platform.stack.auth, timeout=60.0
    )
    assert r.status_code == 202
    wait_revolutions(revolutions)
    page.page.wait_for_function(
        "() => document.getElementById('live-status').textContent.includes('closed')", timeout=60_000
    )
    view = platform.get(f"/api/v1/sessions/{sid}/live")
    assert [r["revolution"] for r in view["revolutions"]] == list(range(revolutions))
    for r in view["revolutions"]:
        blade = min(a["blade"] for a in r["azimuths"])
        want = [
            a["tip_flap_mm"] for a in sorted(r["azimuths"], key=lambda a: a["psi_deg"]) if a["blade"] == blade
        ]
        assert page.trace("live-tip-plot", f"revolution {r['revolution']}")["y"] == pytest.approx(want)
    assert page.trace("live-tpp-plot", "cone")["y"] == pytest.approx(
        [r["cone_deg"] for r in view["revolutions"]]
    )
    assert f"Revolution {revolutions - 1}: cone" in page.page.text_content("#live-status")
    page.screenshot("session-live-view")
    assert page.errors == []
    # Closed, the session is processed whole as an uploaded one is: it ends succeeded (and the
    # campaign's other pages, tested next, see no session of it still processing).
    deadline = time.monotonic() + 180.0
    while (status := platform.get(f"/api/v1/sessions/{sid}")["status"]) not in ("succeeded", "failed"):
        assert time.monotonic() < deadline, f"the closed stream is still {status!r} after 180 s"
        time.sleep(0.5)
    assert status == "succeeded"
