"""The campaigns, campaign and compare pages on the processed campaign: they load clean (no page
or console error, checked by the ``page`` fixture), show the API's campaigns and sessions, and
the compare page's overlays and collective sweep hold the API's numbers; a session waiting for
a reference, then failed because of it, says why on the campaign page."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest
from e2e.campaign import CYCLIC, DOWN, UP
from e2e.expected import CURVE_ABS_MM, harmonic_law, polyval, rows_at, tip_flap
from support.formats import labelled, write_campaign_folder
from support.platform import zip_folder

pytestmark = pytest.mark.e2e


def test_campaigns_page_lists_the_campaign(page: Any, platform: Any) -> None:
    campaigns = platform.get("/api/v1/campaigns")
    page.goto("/")
    page.page.wait_for_selector("#campaigns-table table")
    links = page.page.eval_on_selector_all(
        "#campaigns-table a", "as => as.map(a => [a.textContent, a.getAttribute('href')])"
    )
    assert [[c["name"], f"/campaigns/{c['id']}"] for c in campaigns] == links
    page.screenshot("campaigns")
    page.page.click(f"#campaigns-table a[href='/campaigns/{platform.campaign_id}']")
    page.page.wait_for_url(f"**/campaigns/{platform.campaign_id}")


def test_campaign_page_shows_the_sessions_states(page: Any, platform: Any) -> None:
    campaign = platform.get(f"/api/v1/campaigns/{platform.campaign_id}")
    page.goto(f"/campaigns/{platform.campaign_id}")
    page.page.wait_for_selector("body[data-ready='1']")
    rows = page.page.evaluate(
        "() => [...document.querySelectorAll('table.sessions tbody tr')].map("
        "tr => [...tr.cells].map(c => c.textContent.trim()))"
    )
    by_label = {r[1]: r for r in rows}
    assert set(by_label) == {s["label"] for s in campaign["sessions"]}
    for s in campaign["sessions"]:
        row = by_label[s["label"]]
        approach = f" ({s['collective_approach']})" if s["collective_approach"] else ""
        assert row[2] == s["role"]
        assert row[3] == f"{s['rotor_speed_rpm']:.0f}"
        assert row[4] == f"{s['collective_deg']:.1f} deg{approach}"
        assert row[5] == f"{s['cyclic_deg']:.1f}"
        assert row[6] == str(s["frames"]["revolutions"])
        assert row[8] == s["status"]
        if s["id"] in platform.sessions.values():
            assert s["status"] == "succeeded"
    assert page.page.text_content("#campaign-title") == campaign["name"]
    # The rig check made when the scene was measured: its figures, as the API gives them.
    doctor = campaign["calibration"]["doctor"]
    check = page.page.text_content("section.rig-check")
    g = doctor["geometry"]
    assert (
        f"Baseline {g['baseline_mm']:.1f} mm ({g['baseline_axis']}, right camera towards {g['right_side']})"
        in check
    )
    lo, hi = campaign["calibration"]["scene"]["marker_px"]
    assert f"Markers {lo:.1f}\u2013{hi:.1f} px across" in check
    assert f"{len(doctor['frames'])} of {len(doctor['frames'])} probed reference frames give points" in check
    assert doctor["ok"] is True
    # The campaign's cyclic deltas, as the API gives them.
    cyclic = platform.get(f"/api/v1/campaigns/{platform.campaign_id}/cyclic")["cyclic"]
    entry = next(c for c in cyclic if c["label"] == CYCLIC)
    page.wait_plotted("cyclic-campaign-plot")
    deltas = page.trace("cyclic-campaign-plot", f"deltas:{CYCLIC}")
    assert deltas["y"] == [d["delta_mm"] for d in entry["deltas"]]
    assert f"r/R = {entry['r_over_R']:.2f}" in page.page.text_content("#cyclic-section")
    # "Download all": the campaign's zip, named after it.
    href = page.page.get_attribute("#campaign-export", "href")
    assert href == f"/api/v1/campaigns/{platform.campaign_id}/export.zip"
    with page.page.expect_download() as info:
        page.page.click("#campaign-export")
    assert info.value.suggested_filename == f"{campaign['name']}.zip"
    page.screenshot("campaign")

    # Tick two sessions from the keyboard and compare them.
    for label in (DOWN, UP):
        page.page.focus(f"input[aria-label='Select {label} for comparison']")
        page.page.keyboard.press("Space")
    assert page.page.is_enabled("#compare-selected")
    page.page.click("#compare-selected")
    page.page.wait_for_url("**/compare?sessions=*")
    page.page.wait_for_selector("body[data-ready='1']")
    assert page.page.url.endswith(f"sessions={platform.sessions[DOWN]},{platform.sessions[UP]}")


def test_compare_page_overlays_and_sweep(page: Any, platform: Any) -> None:
    labels = (DOWN, UP, CYCLIC)
    ids = [platform.sessions[label] for label in labels]
    data = {
        label: platform.get(f"/api/v1/compare?sessions={platform.sessions[label]}")["sessions"][0]
        for label in labels
    }
    for d in data.values():  # the documented shapes: ModeSetOut and TimeLawsOut
        d["modes"], d["laws"] = d["modes"]["fits"], d["laws"]["laws"]
    page.goto(f"/compare?sessions={','.join(ids)}")
    page.page.wait_for_selector("body[data-ready='1']")

    # The sweep: up and down approaches apart, the cyclic session left out.
    up = page.trace("sweep-plot", "sweep:up")
    down = page.trace("sweep-plot", "sweep:down")
    assert up["x"] == [data[UP]["session"]["collective_deg"]]
    assert up["y"] == [pytest.approx(tip_flap(data[UP]["flap"]), abs=1e-9)]
    assert down["x"] == [data[DOWN]["session"]["collective_deg"]]
    assert down["y"] == [pytest.approx(tip_flap(data[DOWN]["flap"]), abs=1e-9)]
    assert "1 other session left out" in page.page.text_content("#sweep-note")

    # Mode overlays at the first azimuth, time-law overlays at the tip marker.
    az0 = min(r["azimuth_index"] for r in data[DOWN]["flap"])
    tip = max(data[DOWN]["laws"], key=lambda law: law["r_over_R"])["marker_id"]
    assert page.page.input_value("#compare-marker") == str(tip)
    for label, sid in zip(labels, ids, strict=True):
        rows = sorted(rows_at(data[label]["flap"], azimuth_index=az0), key=lambda r: r["r_over_R"])
        measured = page.trace("compare-modes-plot", f"measured:{sid}")
        assert measured["y"] == [r["flap_mm"] for r in rows]
        mode = next(m for m in data[label]["modes"] if m["azimuth_index"] == az0)
        fit = page.trace("compare-modes-plot", f"fit:{sid}")
        for x, y in zip(fit["x"], fit["y"], strict=True):
            assert y == pytest.approx(polyval(mode["coefficients"], x), abs=CURVE_ABS_MM)
        means = sorted(rows_at(data[label]["flap"], marker_id=tip), key=lambda r: r["azimuth_deg"])
        assert page.trace("compare-laws-plot", f"mean:{sid}")["y"] == [r["flap_mm"] for r in means]
        law = next(x for x in data[label]["laws"] if x["marker_id"] == tip)
        curve = page.trace("compare-laws-plot", f"harmonic-fit:{sid}")
        for x, y in zip(curve["x"], curve["y"], strict=True):
            assert y == pytest.approx(harmonic_law(law["harmonic_fit"], x), abs=CURVE_ABS_MM)
    page.screenshot("compare")

    # Another azimuth from the select redraws the mode overlay.
    other = sorted({r["azimuth_deg"] for r in data[DOWN]["flap"]})[3]
    before = page.wait_plotted("compare-modes-plot")
    page.page.select_option("#compare-azimuth", index=3)
    page.wait_plotted("compare-modes-plot", after=before)
    rows = sorted(rows_at(data[DOWN]["flap"], azimuth_deg=other), key=lambda r: r["r_over_R"])
    assert page.trace("compare-modes-plot", f"measured:{ids[0]}")["y"] == [r["flap_mm"] for r in rows]


def test_compare_page_shows_a_minus_b_with_its_combined_u95(page: Any, platform: Any) -> None:
    # A: the 1 deg cyclic session; B: its 4 deg base, then the other approach. One campaign: they
    # share the reference and the calibration, which cancel in every difference.
    labels = (CYCLIC, DOWN, UP)
    ids = [platform.sessions[label] for label in labels]
    body = platform.get(f"/api/v1/compare?sessions={','.join(ids)}&diff=true")
    first, second = body["differences"]
    assert (first["a_label"], first["b_label"], second["b_label"]) == labels
    assert "reference" in first["shared"]
    page.goto(f"/compare?sessions={','.join(ids)}")
    page.page.wait_for_selector("body[data-ready='1']")
    page.wait_plotted("diff-flap-plot")
    tip = max(r["marker_id"] for r in first["flap"])
    assert page.page.input_value("#diff-marker") == str(tip)
    rows = sorted((r for r in first["flap"] if r["marker_id"] == tip), key=lambda r: r["azimuth_index"])
    flap = page.trace("diff-flap-plot", "diff-flap")
    assert flap["x"] == [r["azimuth_deg"] for r in rows]
    assert flap["y"] == [r["diff"] for r in rows]
    assert flap["error_y"]["array"] == [r["u95"] for r in rows]
    # Filled where the 95 % interval leaves out 0, open where the difference is within the noise.
    assert flap["marker"]["symbol"] == ["circle" if r["beyond_noise"] else "circle-open" for r in rows]
    counts = page.page.text_content("#diff-counts")
    assert f"{first['counts']['flap']['beyond_noise']}" in counts and "shared (cancels): " in counts
    harmonics = page.page.text_content("#diff-harmonics-table")
    amp1 = next(
        r
        for r in first["harmonics"]
        if r["marker_id"] == tip and r["k"] == 1 and r["quantity"] == "amplitude_mm"
    )
    assert f"{amp1['diff']:.3f} \u00b1 {amp1['u95']:.3f}" in harmonics
    page.page.locator("#diff-section").scroll_into_view_if_needed()
    page.screenshot("compare-differences")
    # B from the select: the other approach; no cyclic deltas to compare (it has none).
    before = page.wait_plotted("diff-flap-plot")
    page.page.select_option("#diff-b", index=1)
    page.wait_plotted("diff-flap-plot", after=before)
    rows = sorted((r for r in second["flap"] if r["marker_id"] == tip), key=lambda r: r["azimuth_index"])
    assert page.trace("diff-flap-plot", "diff-flap")["y"] == [r["diff"] for r in rows]
    assert "both sessions must be cyclic sessions" in page.page.text_content("#diff-cyclic-table")


def test_compare_page_without_sessions_offers_the_chooser(page: Any, platform: Any) -> None:
    page.goto("/compare")
    page.page.wait_for_selector("#chooser-submit")
    page.page.check(f"#chooser input[value='{platform.sessions[DOWN]}']")
    page.page.check(f"#chooser input[value='{platform.sessions[CYCLIC]}']")
    page.page.click("#chooser-submit")
    page.page.wait_for_selector("body[data-ready='1']")
    assert page.page.url.endswith(f"sessions={platform.sessions[DOWN]},{platform.sessions[CYCLIC]}")


def test_campaign_page_says_what_a_session_waits_for_and_why_it_failed(
    page: Any, platform: Any, tmp_path: Path
) -> None:
    """A campaign of uniform grey frames (no marker anywhere): its measurement session waits for a
    reference session, and says so; the reference then uploaded fails, and so does the session,
    whose row shows the reference's failure and, one click away, what to do."""
    api = f"{platform.base_url}/api/v1"
    auth = platform.stack.auth
    root = write_campaign_folder(tmp_path / "grey", sessions={"m1": labelled("m1")})
    r = httpx.post(
        f"{api}/campaigns", content=zip_folder(root), headers={"Content-Type": "application/zip", **auth}
    )
    assert r.status_code == 201, r.text
    cid, (m1,) = r.json()["id"], r.json()["sessions"]
    try:
        page.goto(f"/campaigns/{cid}")
        note = page.page.wait_for_selector("table.sessions .job-error", timeout=60_000)
        waiting = platform.get(f"/api/v1/jobs/{m1['job_id']}")
        assert (waiting["status"], waiting["reason_code"]) == ("running", "no_reference")
        # The note's first clause shown, the whole of it (what to do) one click away.
        assert (
            note.query_selector("summary").text_content()
            == "waiting for a reference session: none uploaded yet"
        )
        assert note.query_selector("p").text_content() == waiting["error"]
        assert "waiting for reference frames 0 %" in page.page.text_content("table.sessions tbody tr")

        ref = write_campaign_folder(tmp_path / "ref", sessions={"ref": labelled("ref", "reference")})
        r = httpx.post(
            f"{api}/campaigns/{cid}/sessions",
            content=zip_folder(ref / "sessions" / "ref"),
            headers={"Content-Type": "application/zip", **auth},
        )
        assert r.status_code == 202, r.text
        # The page follows the campaign while anything runs: m1's row turns to the failure.
        page.page.wait_for_function(
            "() => [...document.querySelectorAll('table.sessions tbody tr')].some("
            "tr => tr.cells[1].textContent === 'm1' && tr.cells[8].textContent === 'failed')",
            timeout=60_000,
        )
        failed = platform.get(f"/api/v1/jobs/{m1['job_id']}")
        assert (failed["status"], failed["reason_code"]) == ("failed", "reference_failed")
        assert failed["error"].startswith("the campaign's reference session 'ref' failed: ")
        row = page.page.locator("table.sessions tbody tr", has_text="m1")
        assert row.locator("td").nth(8).text_content() == "failed"
        summary = row.locator("details.job-error summary")
        assert summary.text_content() == failed["error"][:90].rsplit(" ", 1)[0] + "\u2026"
        full = row.locator("details.job-error p")
        assert full.is_hidden()
        summary.click()
        assert full.is_visible() and full.text_content() == failed["error"]
        assert "this session restarts by itself" in full.text_content()
        page.screenshot("campaign-reference-failed")

        # The session's own page says the same, and offers no reprocess (it would fail again).
        page.goto(f"/sessions/{m1['id']}")
        page.page.wait_for_selector("body[data-session-status='failed']")
        assert page.page.text_content("#job-error") == failed["error"]
        message = page.page.text_content("#session-message")
        assert "Processing failed because of the campaign's reference session." in message
        assert "restarts by itself once a new reference session is uploaded" in message
        assert page.page.query_selector("#reprocess") is None
    finally:
        assert httpx.delete(f"{api}/campaigns/{cid}", headers=auth).status_code == 204
