"""The session page on processed sessions: every figure holds the API's numbers (read back from
the plotly graphs in the DOM), the controls work from the keyboard, counts and CSV links are
right, and a reference session says what it is."""

from __future__ import annotations

import csv
import io
import json
import zipfile
from typing import Any

import httpx
import numpy as np
import pytest
from e2e.campaign import CYCLIC, DOWN, REFERENCE
from e2e.expected import (
    CURVE_ABS_MM,
    cyclic_sine,
    harmonic_law,
    mode_u95,
    paper_law,
    polyval,
    rows_at,
    split_none,
)

from flapscope.formats.images import encode_png

pytestmark = pytest.mark.e2e

FLAP_COLUMNS = "azimuth_index,azimuth_deg,marker_id,r_mm,r_over_R,flap_mm,flap_std_mm,n_used,n_rejected,flap_u_mm,flap_u95_mm"


def results(platform: Any, label: str) -> dict[str, Any]:
    sid = platform.sessions[label]
    base = f"/api/v1/sessions/{sid}"
    out = {"id": sid, "campaign": platform.get(f"/api/v1/campaigns/{platform.campaign_id}")}
    for kind in ("flap", "modes", "laws", "leadlag", "points", "summary"):
        out[kind] = platform.get(f"{base}/{kind}")
    # The documented shapes (backend/result_schemas.py), as rows to compare with the plots.
    out["modes"] = out["modes"]["fits"]
    out["laws"] = out["laws"]["laws"]
    ll = out["leadlag"]
    cols = ("azimuth_index", "azimuth_deg", "lag_deg", "lag_std_deg", "n_used", "n_rejected", "lag_u95_deg")
    out["leadlag"] = [dict(zip(cols, v, strict=True)) for v in zip(*(ll[c] for c in cols), strict=True)]
    pts = out["points"]
    out["points"] = [
        {
            "revolution": rev,
            "azimuth_index": az,
            "marker_id": m,
            "x_mm": x,
            "y_mm": y,
            "z_mm": z,
            "residual_px": e,
        }
        for rev, az, m, (x, y, z), e in zip(
            pts["revolution"],
            pts["azimuth_index"],
            pts["marker_id"],
            pts["xyz_hub_mm"],
            pts["residual_px"],
            strict=True,
        )
    ]
    return out


def open_session(page: Any, sid: str) -> None:
    page.goto(f"/sessions/{sid}")
    page.page.wait_for_selector("body[data-session-status='succeeded']")


def assert_mode_one(page: Any, r: dict[str, Any], azimuth_index: int, hinge: float) -> None:
    rows = sorted(rows_at(r["flap"], azimuth_index=azimuth_index), key=lambda x: x["r_over_R"])
    measured = page.trace("modes-plot", "measured")
    assert measured["x"] == [x["r_over_R"] for x in rows]
    assert measured["y"] == [x["flap_mm"] for x in rows]
    # Error bars: each mean's U95 as the API gives it; none (null) where it is unknown.
    assert measured["error_y"]["array"] == [x["flap_u95_mm"] for x in rows]
    mode = next(m for m in r["modes"] if m["azimuth_index"] == azimuth_index)
    fit = page.trace("modes-plot", "fit")
    # The fit's U95 band: the curve +- u_k95 sqrt(v' u_cov v) at every x of the curve.
    band = page.trace("modes-plot", "fit-band")
    n = len(fit["x"])
    assert band["x"][:n] == fit["x"] and band["x"][n:] == fit["x"][::-1]
    for x, y, up, low in zip(fit["x"], fit["y"], band["y"][:n], band["y"][n:][::-1], strict=True):
        u = mode_u95(mode, x)
        assert u is not None and up == pytest.approx(y + u, abs=CURVE_ABS_MM)
        assert low == pytest.approx(y - u, abs=CURVE_ABS_MM)
    assert fit["x"][0] == pytest.approx(hinge, abs=1e-12)
    assert fit["x"][-1] == pytest.approx(max(1.0, rows[-1]["r_over_R"]), abs=1e-12)
    for x, y in zip(fit["x"], fit["y"], strict=True):
        assert y == pytest.approx(polyval(mode["coefficients"], x), abs=CURVE_ABS_MM)
    assert fit["y"][0] == pytest.approx(0.0, abs=1e-6)  # the constraint, as the fit holds it
    hinge_trace = page.trace("modes-plot", "hinge")
    assert hinge_trace["x"] == [pytest.approx(hinge, abs=1e-15)] and hinge_trace["y"] == [0]
    assert f"{mode['rms_mm']:.3f} mm" in page.page.text_content("#modes-rms")


def test_flap_mode_per_azimuth(page: Any, platform: Any) -> None:
    r = results(platform, DOWN)
    rotor = r["campaign"]["spec"]["rotor"]
    hinge = rotor["hinge_offset_mm"] / rotor["tip_radius_mm"]
    azimuths = sorted({x["azimuth_index"] for x in r["flap"]})
    open_session(page, r["id"])
    rev = page.wait_plotted("modes-plot")
    assert_mode_one(page, r, azimuths[0], hinge)
    page.screenshot("session-modes")

    # The azimuth selector from the keyboard: arrow down in the select, then the Next button.
    page.page.focus("#azimuth-select")
    page.page.keyboard.press("ArrowDown")
    rev = page.wait_plotted("modes-plot", after=rev)
    assert_mode_one(page, r, azimuths[1], hinge)
    page.page.focus("#azimuth-next")
    page.page.keyboard.press("Enter")
    rev = page.wait_plotted("modes-plot", after=rev)
    assert_mode_one(page, r, azimuths[2], hinge)
    # Previous wraps round from the first azimuth to the last.
    page.page.select_option("#azimuth-select", str(azimuths[0]))
    rev = page.wait_plotted("modes-plot", after=rev)
    page.page.click("#azimuth-prev")
    rev = page.wait_plotted("modes-plot", after=rev)
    assert_mode_one(page, r, azimuths[-1], hinge)

    # The map: arrow keys move the radio group from "One azimuth" to "Map over azimuth and r/R".
    page.page.focus("input[name='modes-view'][value='one']")
    page.page.keyboard.press("ArrowRight")
    page.wait_plotted("modes-plot", after=rev)
    stations_rev = page.wait_plotted("stations-plot")
    heat = page.trace("modes-plot", "map")
    modes = sorted(r["modes"], key=lambda m: m["azimuth_deg"])
    assert heat["type"] == "heatmap" and heat["x"] == [m["azimuth_deg"] for m in modes]
    assert heat["y"][0] == pytest.approx(hinge, abs=1e-12)
    for j, x in enumerate(heat["y"]):
        for i, m in enumerate(modes):
            assert heat["z"][j][i] == pytest.approx(polyval(m["coefficients"], x), abs=CURVE_ABS_MM)
    # Flap at the stations against azimuth, each with its U95 from the fit's budget.
    stations = platform.get(f"/api/v1/sessions/{r['id']}/modes")["stations"]
    assert stations == [0.3, 0.5, 0.7, 0.9]
    for s in stations:
        t = page.trace("stations-plot", f"station:{s}")
        assert t["x"] == [m["azimuth_deg"] for m in modes]
        for m, y, u in zip(modes, t["y"], t["error_y"]["array"], strict=True):
            assert y == pytest.approx(polyval(m["coefficients"], s), abs=CURVE_ABS_MM)
            assert u == pytest.approx(mode_u95(m, s), abs=CURVE_ABS_MM)
    low, high = min(m["rms_mm"] for m in r["modes"]), max(m["rms_mm"] for m in r["modes"])
    assert f"{low:.3f} to {high:.3f} mm" in page.page.text_content("#modes-rms")
    page.screenshot("session-modes-map")
    # Other stations, typed in.
    page.page.fill("#stations-input", "0.6")
    page.page.press("#stations-input", "Enter")
    page.wait_plotted("stations-plot", after=stations_rev)
    data = page.plot_data("stations-plot")
    assert [t["meta"] for t in data] == ["station:0.6"]
    table = page.page.text_content("#modes-fit-table")
    m0 = modes[0]
    assert f"{polyval(m0['coefficients'], 0.6):.2f} \u00b1 {mode_u95(m0, 0.6):.2f}" in table


def test_time_law_at_a_marker_and_at_r_over_R(page: Any, platform: Any) -> None:
    r = results(platform, DOWN)
    m_per_rev = r["campaign"]["spec"]["azimuths_per_rev"]
    step = 360.0 / m_per_rev
    az0 = r["campaign"]["spec"]["azimuth0_deg"]
    open_session(page, r["id"])
    rev = page.wait_plotted("law-plot")
    tip = max(r["laws"], key=lambda law: law["r_over_R"])
    assert page.page.input_value("#marker-select") == str(tip["marker_id"])

    def check_marker(law: dict[str, Any]) -> None:
        means = sorted(rows_at(r["flap"], marker_id=law["marker_id"]), key=lambda x: x["azimuth_index"])
        mean = page.trace("law-plot", "mean")
        assert mean["x"] == [x["azimuth_deg"] for x in means]
        assert mean["y"] == [x["flap_mm"] for x in means]
        assert mean["error_y"]["array"] == [x["flap_u95_mm"] for x in means]
        samples = page.trace("law-plot", "samples")
        series = law["series"]
        assert samples["y"] == series["flap_mm"]
        assert samples["x"] == [az0 + (n % m_per_rev) * step for n in range(len(series["flap_mm"]))]
        hf = law["harmonic_fit"]
        # The law is drawn to the order the data support (laws.json's order); all k are listed.
        order = hf["order"] if hf["order"] is not None else len(hf["harmonics"])
        fit = page.trace("law-plot", "harmonic-fit")
        for x, y in zip(fit["x"], fit["y"], strict=True):
            assert y == pytest.approx(harmonic_law(hf, x, order), abs=CURVE_ABS_MM)
        spectrum = page.trace("spectrum-plot", "spectrum")
        assert spectrum["x"] == law["spectrum"]["per_rev"]
        assert spectrum["y"] == law["spectrum"]["amplitude_mm"]
        # Each harmonic's amplitude with its U95 on the spectrum, and its noise floor.
        hs = page.trace("spectrum-plot", "harmonics")
        assert hs["x"] == [h["k"] for h in hf["harmonics"]]
        assert hs["y"] == [h["amplitude_mm"] for h in hf["harmonics"]]
        assert hs["error_y"]["array"] == [h["amplitude_u95_mm"] for h in hf["harmonics"]]
        floor = page.trace("spectrum-plot", "noise-floor")
        assert floor["y"] == [h["noise_floor_mm"] for h in hf["harmonics"]]
        table = page.page.text_content("#harmonics-table")
        for h in hf["harmonics"]:
            verdict = (
                "unknown"
                if h["significant"] is None
                else "significant"
                if h["significant"]
                else "within the noise"
            )
            assert verdict in table
            if h["amplitude_u95_mm"] is not None:
                assert f"{h['amplitude_mm']:.3f} \u00b1 {h['amplitude_u95_mm']:.3f}" in table
        assert f"{law['harmonic_fit']['rms_mm']:.3f} mm" in page.page.text_content("#law-rms")

    check_marker(tip)
    page.screenshot("session-time-law")

    # The paper's fit on request: one curve per revolution of the series.
    page.page.check("#paper-fit")
    rev = page.wait_plotted("law-plot", after=rev)
    paper = page.trace("law-plot", "paper-fit")
    runs_x, runs_y = split_none(paper["x"]), split_none(paper["y"])
    assert len(runs_x) == len(tip["series"]["revolutions"])
    for j, (xs, ys) in enumerate(zip(runs_x, runs_y, strict=True)):
        for x, y in zip(xs, ys, strict=True):
            n = j * m_per_rev + (x - az0) / step
            assert y == pytest.approx(paper_law(tip["paper_fit"], n, m_per_rev), abs=CURVE_ABS_MM)
    page.screenshot("session-time-law-paper")

    # Another marker from the select; then an r/R typed in, evaluated on every mode fit.
    other = min(r["laws"], key=lambda law: law["r_over_R"])
    page.page.select_option("#marker-select", str(other["marker_id"]))
    rev = page.wait_plotted("law-plot", after=rev)
    page.page.uncheck("#paper-fit")
    rev = page.wait_plotted("law-plot", after=rev)
    check_marker(other)
    page.page.fill("#ror-input", "0.5")
    page.page.press("#ror-input", "Enter")
    page.wait_plotted("law-plot", after=rev)
    at = page.trace("law-plot", "modes-at-r")
    modes = sorted(r["modes"], key=lambda m: m["azimuth_index"])
    assert at["x"] == [m["azimuth_deg"] for m in modes]
    for m, y in zip(modes, at["y"], strict=True):
        assert y == pytest.approx(polyval(m["coefficients"], 0.5), abs=CURVE_ABS_MM)


def test_lead_lag_points_counts_and_csv(page: Any, platform: Any) -> None:
    r = results(platform, DOWN)
    open_session(page, r["id"])
    page.wait_plotted("leadlag-plot")
    page.wait_plotted("points-plot")
    ll = page.trace("leadlag-plot", "leadlag")
    assert ll["x"] == [x["azimuth_deg"] for x in r["leadlag"]]
    assert ll["y"] == [x["lag_deg"] for x in r["leadlag"]]
    assert ll["error_y"]["array"] == [x["lag_u95_deg"] for x in r["leadlag"]]
    pts = page.trace("points-plot", "points")
    assert pts["x"] == [p["x_mm"] for p in r["points"]]
    assert pts["y"] == [p["y_mm"] for p in r["points"]]
    assert pts["z"] == [p["z_mm"] for p in r["points"]]

    counts = dict(
        page.page.evaluate(
            "() => [...document.querySelectorAll('#counts tbody tr')].map("
            "tr => [tr.cells[0].textContent, tr.cells[1].textContent])"
        )
    )
    session = platform.get(f"/api/v1/sessions/{r['id']}")
    assert counts["Frames measured"] == str(session["frames"]["measured"])
    assert counts["Flap samples used"] == str(sum(x["n_used"] for x in r["flap"]))
    assert counts["Flap samples rejected (2σ)"] == str(sum(x["n_rejected"] for x in r["flap"]))
    assert counts["Hub-frame points"] == str(len(r["points"]))
    assert counts["Azimuths with a mode fit"] == str(len(r["modes"]))

    hrefs = page.page.eval_on_selector_all("#csv-links a", "as => as.map(a => a.getAttribute('href'))")
    names = {h.rsplit("/", 1)[1] for h in hrefs}
    assert {
        "flap.csv",
        "points.csv",
        "modes.csv",
        "laws.csv",
        "spectrum.csv",
        "paper_fit.csv",
        "series.csv",
        "leadlag.csv",
        "summary.csv",
        "flap_full.csv",
        "export.zip",
    } <= names
    csvs = {}
    for href in hrefs:
        got = httpx.get(f"{platform.base_url}{href}", timeout=60.0)
        assert got.status_code == 200, href
        if href.endswith(".zip"):
            archive = got.content
            continue
        assert got.headers["content-type"].startswith("text/csv"), href
        csvs[href.rsplit("/", 1)[1]] = got.text
    # "Download all": the zip holds the session's every CSV, the same bytes, and a README.
    label = next(s["label"] for s in r["campaign"]["sessions"] if s["id"] == r["id"])
    with zipfile.ZipFile(io.BytesIO(archive)) as zf:
        for name, text in csvs.items():
            if name != "cyclic.csv":
                assert zf.read(f"{label}/{name}").decode() == text, name
        assert "README.md" in zf.namelist()
    flap_csv = httpx.get(f"{platform.base_url}/api/v1/sessions/{r['id']}/flap.csv", timeout=60.0).text
    assert flap_csv.splitlines()[0] == FLAP_COLUMNS
    assert len(list(csv.DictReader(io.StringIO(flap_csv)))) == len(r["flap"])
    # A link downloads the file in the browser too.
    with page.page.expect_download() as info:
        page.page.click("#csv-links a[href$='/flap.csv']")
    assert info.value.suggested_filename == f"{r['campaign']['name']}_{label}_flap.csv"
    page.screenshot("session-full")


def test_cyclic_deltas_with_their_sine_fit(page: Any, platform: Any) -> None:
    cyclic = platform.get(f"/api/v1/campaigns/{platform.campaign_id}/cyclic")["cyclic"]
    entry = next(c for c in cyclic if c["label"] == CYCLIC)
    assert entry["base_label"] == DOWN
    page.goto(f"/sessions/{platform.sessions[CYCLIC]}")
    page.page.wait_for_selector("body[data-session-status='succeeded']")
    page.wait_plotted("cyclic-plot")
    deltas = page.trace("cyclic-plot", f"deltas:{CYCLIC}")
    assert deltas["x"] == [d["azimuth_deg"] for d in entry["deltas"]]
    assert deltas["y"] == [d["delta_mm"] for d in entry["deltas"]]
    assert deltas["error_y"]["array"] == [d["delta_u95_mm"] for d in entry["deltas"]]
    fit = page.trace("cyclic-plot", f"sine-fit:{CYCLIC}")
    for x, y in zip(fit["x"], fit["y"], strict=True):
        assert y == pytest.approx(cyclic_sine(entry["fit"], x), abs=CURVE_ABS_MM)
    assert f"r/R = {entry['r_over_R']:.2f}" in page.page.text_content("#cyclic-message")
    table = page.page.text_content("#cyclic-table")
    f = entry["fit"]
    u = "?" if f["amplitude_u95_mm"] is None else f"{f['amplitude_u95_mm']:.2f}"
    assert f"{f['amplitude_mm']:.2f} \u00b1 {u}" in table and f"{f['phase_deg']:.1f} \u00b1" in table
    page.page.locator("#cyclic-section").scroll_into_view_if_needed()
    page.screenshot("session-cyclic")


def test_the_quality_card_shows_what_the_results_rest_on(page: Any, platform: Any) -> None:
    r = results(platform, DOWN)
    calibration = r["campaign"]["calibration"]
    hub = platform.get(f"/api/v1/campaigns/{platform.campaign_id}/hub_residuals")
    open_session(page, r["id"])
    page.page.wait_for_selector("#quality-residuals")

    def cells(table_id: str) -> list[list[str]]:
        return page.page.evaluate(
            "(id) => [...document.querySelectorAll(`#${id} tbody tr`)].map(tr => [...tr.cells].map(c => c.textContent))",
            table_id,
        )

    # Calibration: supplied solved (with its covariance): no per-view errors, each parameter's std.
    assert calibration["report"] is None and calibration["std"]
    assert page.page.is_visible("#quality-no-views")
    std = dict(cells("quality-std"))
    assert set(std) == set(calibration["std"])
    assert all(float(std[k]) == pytest.approx(v, rel=1e-12) for k, v in calibration["std"].items())
    # The hub frame's axis residual per marker, the detection's rejections by reason.
    axis = cells("quality-axis")
    assert [int(a[0]) for a in axis] == [m["marker_id"] for m in hub["residuals"]]
    assert [a[1] for a in axis] == [f"{m['rms_mm']:.3f}" for m in hub["residuals"]]
    rejected = dict(cells("quality-rejections"))
    assert rejected == {k: str(v) for k, v in r["summary"]["rejected"].items()}
    # The centres: the median and the largest reprojection residual of the session's points.
    res = sorted(p["residual_px"] for p in r["points"])
    centres = dict(cells("quality-residuals"))
    assert centres["points"] == str(len(res)) and centres["largest"] == f"{res[-1]:.4f}"
    page.page.locator("#quality-section").scroll_into_view_if_needed()
    page.screenshot("session-quality")


def test_reference_session_says_what_it_is(page: Any, platform: Any) -> None:
    sid = platform.sessions[REFERENCE]
    points = platform.get(f"/api/v1/sessions/{sid}/points")
    open_session(page, sid)
    page.wait_plotted("points-plot")
    assert "reference session" in page.page.text_content("#session-message")
    for section in ("modes-section", "law-section", "cyclic-section", "leadlag-section"):
        assert page.page.is_hidden(f"#{section}"), section
    assert page.trace("points-plot", "points")["z"] == [xyz[2] for xyz in points["xyz_hub_mm"]]
    page.screenshot("session-reference")


def test_failed_session_shows_the_job_error(page: Any, platform: Any) -> None:
    """A session whose frames hold no marker fails; its page says so and quotes the job's error."""
    spec = json.loads((platform.folder / "sessions" / DOWN / "session.json").read_text())
    black = encode_png(np.zeros((1024, 1024), dtype=np.uint8), compression=9)
    frames = [
        {"revolution": 0, "azimuth_index": a, "left": f"left/a{a:02d}.png", "right": f"right/a{a:02d}.png"}
        for a in range(spec["azimuths_per_rev"])
    ]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("session.json", json.dumps({**spec, "label": "all-black", "frames": frames}))
        for f in frames:
            zf.writestr(f["left"], black)
            zf.writestr(f["right"], black)
    r = httpx.post(
        f"{platform.base_url}/api/v1/campaigns/{platform.campaign_id}/sessions",
        content=buf.getvalue(),
        headers={"Content-Type": "application/zip", **platform.stack.auth},
        timeout=120.0,
    )
    assert r.status_code == 202, r.text
    created = r.json()
    page.goto(f"/sessions/{created['id']}")
    page.page.wait_for_selector("body[data-session-status='failed']", timeout=120_000)
    job = platform.get(f"/api/v1/jobs/{created['job_id']}")
    assert job["status"] == "failed" and job["error"]
    assert page.page.text_content("#job-error") == job["error"]
    assert "Processing failed" in page.page.text_content("#session-message")
    assert page.page.is_hidden("#results")
    page.screenshot("session-failed")

    # Reprocess from the page (with the token saved): a new job runs, and fails the same way.
    page.page.fill("#token-input", platform.stack.token)
    page.page.click("text=Save token")
    page.page.click("#reprocess")
    page.page.wait_for_selector(
        f"body[data-session-status='failed']:not([data-job-id='{created['job_id']}'])", timeout=120_000
    )
    session = platform.get(f"/api/v1/sessions/{created['id']}")
    assert session["job"]["id"] != created["job_id"] and session["job"]["status"] == "failed"
    assert page.page.get_attribute("body", "data-job-id") == session["job"]["id"]
    assert page.page.text_content("#job-error") == session["job"]["error"]
