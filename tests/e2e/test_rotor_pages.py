"""The rotor on the dashboard: every marked blade compared on the session page (a table a blade,
the track split against the campaign's tolerance, each blade's height round the disk, the
tip-path plane in 3D) and the tip-path plane across the campaign's sessions; every figure holds
the API's numbers, read back from the plotly graphs in the DOM."""

from __future__ import annotations

import math
from typing import Any

import pytest
from e2e.campaign import CYCLIC, DOWN, REFERENCE, TOLERANCE_MM

pytestmark = pytest.mark.e2e


def _by_blade(rows: list[dict[str, Any]], key: str) -> dict[int, list[Any]]:
    out: dict[int, list[Any]] = {}
    for r in sorted(rows, key=lambda r: (r["blade"], r["azimuth_index"])):
        out.setdefault(r["blade"], []).append(r[key])
    return out


def _open(page: Any, sid: str) -> None:
    page.goto(f"/sessions/{sid}")
    page.page.wait_for_selector("body[data-session-status='succeeded']")


def test_the_session_page_compares_every_blade(page: Any, platform: Any) -> None:
    sid = platform.sessions[DOWN]
    rotor = platform.get(f"/api/v1/sessions/{sid}/rotor")
    track = platform.get(f"/api/v1/sessions/{sid}/track")
    assert len(rotor["blades"]) == 4 and track == rotor["track"]
    _open(page, sid)
    for plot in ("track-plot", "tip-plot", "tpp-plot"):
        page.wait_plotted(plot)
    split, u95, tip = (_by_blade(track, k) for k in ("split_mm", "split_u95_mm", "tip_flap_mm"))
    for b in range(4):
        t = page.trace("track-plot", f"split:{b}")
        assert t["y"] == split[b] and t["error_y"]["array"] == u95[b]
        assert t["x"] == [
            r["azimuth_deg"] for r in sorted(track, key=lambda r: r["azimuth_index"]) if r["blade"] == b
        ]
        assert page.trace("tip-plot", f"tip:{b}")["y"] == tip[b]
        assert page.trace("tpp-plot", f"tips:{b}")["z"] == tip[b]
    # The tolerance line is the campaign's (campaign.json track.tolerance_mm).
    tol = page.trace("track-plot", "tolerance")
    assert tol["y"] == [TOLERANCE_MM, TOLERANCE_MM, None, -TOLERANCE_MM, -TOLERANCE_MM]
    # The tip-path plane: its centre at the cone's height over the lever, its rim at the tilts'.
    plane = page.trace("tpp-plot", "tpp")
    tpp, lever = rotor["tip_path_plane"], rotor["station_r_mm"] - rotor["hinge_offset_mm"]
    assert plane["z"][0] == pytest.approx(lever * math.tan(math.radians(tpp["cone_deg"])), rel=1e-12)
    rim0 = math.radians(tpp["cone_deg"] + tpp["tilt_1c_deg"])  # psi = 0
    assert plane["z"][1] == pytest.approx(lever * math.tan(rim0), rel=1e-12)
    # The table: a row a blade, each value with its U95, and whether the split is within the noise.
    rows = page.page.evaluate(
        "() => [...document.querySelectorAll('#rotor-blades tbody tr')].map(tr => [...tr.cells].map(c => c.textContent))"
    )
    assert len(rows) == 4
    for row, b in zip(rows, rotor["blades"], strict=True):
        assert row[0] == str(b["blade"])
        assert row[1] == f"{b['cone_deg']:.3f} \u00b1 {b['cone_u95_deg']:.3f}"
        assert row[4] == f"{b['split_mm']:.2f} \u00b1 {b['split_u95_mm']:.2f}"
        assert row[5] == ("yes" if b["within_noise"] else "no")
    assert f"cone {tpp['cone_deg']:.3f}" in page.page.text_content("#tpp-line")
    page.page.locator("#rotor-section").scroll_into_view_if_needed()
    page.screenshot("session-rotor")

    # A tolerance set here holds for every session of the campaign, after a reload too.
    before = page.wait_plotted("track-plot")
    page.page.fill("#tolerance-input", "1.5")
    page.page.press("#tolerance-input", "Enter")
    page.wait_plotted("track-plot", after=before)
    assert page.trace("track-plot", "tolerance")["y"] == [1.5, 1.5, None, -1.5, -1.5]
    _open(page, platform.sessions[CYCLIC])
    page.wait_plotted("track-plot")
    assert page.trace("track-plot", "tolerance")["y"] == [1.5, 1.5, None, -1.5, -1.5]
    assert page.page.input_value("#tolerance-input") == "1.5"
    hrefs = page.page.eval_on_selector_all("#csv-links a", "as => as.map(a => a.getAttribute('href'))")
    assert {"track.csv", "rotor.csv", "flap_blades.csv"} <= {h.rsplit("/", 1)[1] for h in hrefs}


def test_the_reference_session_has_no_comparison(page: Any, platform: Any) -> None:
    _open(page, platform.sessions[REFERENCE])
    page.wait_plotted("points-plot")
    assert page.page.is_hidden("#rotor-section")


def test_the_campaign_page_plots_the_tip_path_plane_against_collective_and_cyclic(
    page: Any, platform: Any
) -> None:
    tpp = platform.get(f"/api/v1/campaigns/{platform.campaign_id}/tpp")["sessions"]
    page.goto(f"/campaigns/{platform.campaign_id}")
    page.page.wait_for_selector("body[data-ready='1']")
    page.wait_plotted("tpp-collective-plot")
    page.wait_plotted("tpp-cyclic-plot")
    flat = [r for r in tpp if r["cyclic_deg"] == 0]
    cone = page.trace("tpp-collective-plot", "cone")
    assert cone["x"] == [r["collective_deg"] for r in flat] and cone["y"] == [r["cone_deg"] for r in flat]
    assert cone["error_y"]["array"] == [r["cone_u95_deg"] for r in flat]
    assert page.trace("tpp-collective-plot", "tilt_1c")["y"] == [r["tilt_1c_deg"] for r in flat]
    (cyc,) = [r for r in tpp if r["label"] == CYCLIC]
    assert cyc["base_label"] == DOWN and cyc["delta_tilt_deg"] > 0
    delta = page.trace("tpp-cyclic-plot", "delta_tilt")
    assert delta["x"] == [cyc["cyclic_deg"]] and delta["y"] == [cyc["delta_tilt_deg"]]
    assert page.trace("tpp-cyclic-plot", "delta_1c")["error_y"]["array"] == [cyc["delta_1c_u95_deg"]]
    assert page.trace("tpp-cyclic-plot", "tilt")["y"] == [r["tilt_deg"] for r in tpp]
    labels = page.page.eval_on_selector_all(
        "#tpp-rows tbody tr td:first-child", "tds => tds.map(td => td.textContent)"
    )
    assert labels == [r["label"] for r in tpp]
    page.page.locator("#tpp-section").scroll_into_view_if_needed()
    page.screenshot("campaign-tpp")
