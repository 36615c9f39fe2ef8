"""A live stream through real processes (issue 14, item 5): `flapscope stream` measures the
synthetic rig's frames itself and posts them to a real API on PostgreSQL, a real Celery worker
fits each revolution alone as its last pair arrives, and /live serves it; closing the
session runs the ordinary final fit.

The campaign is the ``small`` preset's rig (seed 0, the true calibration) with only its
reference session uploaded (two revolutions, rendered); the streamed session is its state
750rpm-col4-down, three revolutions rendered in the stream client's workers. Against truth
(flapscope.synth.rotor_truth, the ``expected`` value of each revolution alone, against the
mean of the reference's rendered frames):

- each live revolution's station flap (0.95 R) within STATION_MM = 0.6 mm at every azimuth
  and within STATION_RMS_MM = 0.3 mm RMS over the azimuths (one rendered frame's noise, where
  test_rotor_truth allows 0.6 mm and 0.2 mm RMS for two frames averaged; measured on this
  rig: max 0.19 mm, RMS 0.09 mm);
- each live revolution's cone and tip-path-plane tilts within ANGLE_DEG = 0.01 deg of its
  truth (test_rotor_truth's bound for a session; measured: cone within 0.0006 deg);
- the final fit's tip-path-plane cone within 0.01 deg of the truth over the three revolutions
  (test_rotor_truth's bound), and the live cones' mean within 0.01 deg of it.

The folder source (a folder written pair by pair, a pair dropped by the campaign) and a link
cut mid-batch (every pair kept once) on the same stack. Refusals there too: a bad item is a 422 naming it (and nothing of its batch is kept),
too many pairs a 422 naming the limit, a closed session a 409, a batch sent again changes
nothing.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.flap_tables import zip_rendered
from support.platform_checks import upload
from support.stack import Stack

from flapscope.rotor.periodic import flap_harmonics
from flapscope.synth.campaign import write_campaign
from flapscope.synth.measured import session_of
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.rotor_truth import RotorTruth

pytestmark = pytest.mark.integration

STATE = "750rpm-col4-down"
REF_REVS = 2
REVS = 3
STATION_MM = 0.6
STATION_RMS_MM = 0.3
ANGLE_DEG = 0.01
FINAL_CONE_DEG = 0.01


@dataclass(frozen=True)
class Campaign:
    id: str
    rig: SyntheticRig
    root: Path


@pytest.fixture(scope="module")
def campaign(pg_stack: Stack, tmp_path_factory: pytest.TempPathFactory) -> Campaign:
    full = SyntheticRig.from_preset("small", seed=0)
    only_ref = SyntheticRig(
        full.rig, full.rotor, full.flap, (full.reference,), seed=0, name=full.name, options=full.options
    )
    root = tmp_path_factory.mktemp("live") / "campaign"
    write_campaign(root, preset="small", revolutions=REF_REVS, seed=0, workers=2, rig=only_ref)
    spec = json.loads((root / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    (root / "campaign.json").write_text(json.dumps(spec))
    created = upload(pg_stack, zip_rendered(root))
    return Campaign(created["id"], full, root)


def _truth(rig: SyntheticRig, rev: int | None) -> RotorTruth:
    n = rig.rotor.azimuths_per_rev
    revs = range(REVS) if rev is None else [rev]
    x_s = rig.campaign.track_settings.station_r_over_R
    return RotorTruth(
        rig,
        {
            STATE: {(r, a) for r in revs for a in range(n)},
            rig.reference.label: {(r, a) for r in range(REF_REVS) for a in range(n)},
        },
        station_r_mm=x_s * rig.rotor.tip_radius_mm,
    )


def _truth_angles(rig: SyntheticRig, truth: RotorTruth) -> tuple[float, float, float]:
    state = rig.state(STATE)
    psi, beta = [], []
    for az in range(rig.rotor.azimuths_per_rev):
        h = truth.own(state, 0, az).flap_expected_mm
        assert h is not None
        psi.append(rig.blade_azimuth_deg(az, 0))
        beta.append(truth.beta_deg(h))
    fit = flap_harmonics(psi, beta, per_rev=rig.rotor.azimuths_per_rev)
    c, s = fit.harmonic(1)
    return fit.offset, c, s


def _live(stack: Stack, sid: str, **params: Any) -> Any:
    with stack.client() as c:
        return c.get(f"/api/v1/sessions/{sid}/live", params=params, headers=stack.auth)


def _poll(stack: Stack, sid: str, revs: int, timeout_s: float = 120.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        view = _live(stack, sid).json()
        if len(view["revolutions"]) >= revs:
            return dict(view)
        stack.check_alive()
        assert time.monotonic() < deadline, (view, stack.tails())
        time.sleep(0.2)


def _stream_command(stack: Stack, campaign: Campaign, tmp: Path, *extra: str) -> dict[str, Any]:
    sj = tmp / "session.json"
    sj.write_text(json.dumps(session_of(campaign.rig, campaign.rig.state(STATE)).to_dict()))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flapscope.cli",
            "stream",
            f"synthetic:preset=small,seed=0,state={STATE},revolutions={REVS}",
            "--server",
            stack.base_url,
            "--token",
            stack.token,
            "--campaign",
            campaign.id,
            "--session-json",
            str(sj),
            "--workers",
            "2",
            "--json",
            "--quiet",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def test_flapscope_stream_serves_each_revolution_live_against_truth(
    pg_stack: Stack, campaign: Campaign, tmp_path: Path
) -> None:
    report = _stream_command(pg_stack, campaign, tmp_path, "--crops", "--keep-open")
    sid = report["session_id"]
    assert (report["pairs"], report["failed"], report["revolutions_complete"]) == (REVS * 18, 0, REVS)
    assert report["scene_measured_here"] is False  # the server measured it from the reference
    view = _poll(pg_stack, sid, REVS)
    assert view["open"] is True and view["waiting"] is None
    rig = campaign.rig
    state = rig.state(STATE)
    cones = []
    for live in view["revolutions"]:
        rev = live["revolution"]
        assert live.get("error") is None, live
        # Fitted after its last pair came in, while the session is still open (--keep-open):
        # live. How soon is bench/stream.py's figure (a test checks no wall-clock time).
        assert live["fit_latency_s"] >= 0, live
        truth = _truth(rig, rev)
        errors = []
        for a in live["azimuths"]:
            want = truth.own(state, a["blade"], a["azimuth_index"]).flap_expected_mm
            assert want is not None
            errors.append(a["station_flap_mm"] - want)
        assert len(errors) == rig.rotor.azimuths_per_rev
        print(
            f"revolution {rev}: station flap error max {max(map(abs, errors)):.3f} mm, "
            f"RMS {math.sqrt(np.mean(np.square(errors))):.3f} mm"
        )
        assert max(map(abs, errors)) < STATION_MM
        assert math.sqrt(np.mean(np.square(errors))) < STATION_RMS_MM
        cone, c, s = _truth_angles(rig, truth)
        print(
            f"revolution {rev}: cone {live['cone_deg']:.4f} deg (truth {cone:.4f}), tilt 1c "
            f"{live['tilt_1c_deg']:.4f} ({c:.4f}), 1s {live['tilt_1s_deg']:.4f} ({s:.4f})"
        )
        assert live["cone_deg"] == pytest.approx(cone, abs=ANGLE_DEG)
        assert live["tilt_1c_deg"] == pytest.approx(c, abs=ANGLE_DEG)
        assert live["tilt_1s_deg"] == pytest.approx(s, abs=ANGLE_DEG)
        cones.append(live["cone_deg"])
    # The poll is cheap: the same answer again is a 304; the cursor gives nothing newer.
    r = _live(pg_stack, sid)
    with pg_stack.client() as c:
        again = c.get(
            f"/api/v1/sessions/{sid}/live", headers={**pg_stack.auth, "If-None-Match": r.headers["ETag"]}
        )
    assert again.status_code == 304
    assert _live(pg_stack, sid, since=view["cursor"]).json()["revolutions"] == []
    # The audit crops were kept, traceable to their pair.
    with pg_stack.client() as c:
        frames = c.get(f"/api/v1/sessions/{sid}/frames", headers=pg_stack.auth).json()
        assert len(frames) == REVS * 18 and {f["status"] for f in frames} == {"measured"}
        crops = c.get(f"/api/v1/sessions/{sid}/frames/1/5/crops", headers=pg_stack.auth).json()
        assert crops and {k["side"] for k in crops} == {"left", "right"}
        png = c.get(f"/api/v1/sessions/{sid}/frames/1/5/crops/0", headers=pg_stack.auth)
        assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
        r = c.post(f"/api/v1/sessions/{sid}/close", headers=pg_stack.auth)
        assert r.status_code == 202, r.text
        pg_stack.wait_jobs([r.json()["job_id"]])
        rotor = c.get(f"/api/v1/sessions/{sid}/rotor", headers=pg_stack.auth).json()
        # Closed: no more measurements.
        r = c.post(
            f"/api/v1/sessions/{sid}/measurements",
            json={"frames": [_error_item(0, 0)]},
            headers=pg_stack.auth,
        )
        assert r.status_code == 409 and "closed" in r.json()["detail"]
    cone, _, _ = _truth_angles(rig, _truth(rig, None))
    final = rotor["tip_path_plane"]["cone_deg"]
    print(f"final cone {final:.4f} deg, truth {cone:.4f}, live mean {np.mean(cones):.4f}")
    assert final == pytest.approx(cone, abs=FINAL_CONE_DEG)
    assert float(np.mean(cones)) == pytest.approx(final, abs=FINAL_CONE_DEG)


def _error_item(rev: int, az: int) -> dict[str, Any]:
    return {"revolution": rev, "azimuth_index": az, "error": "no marker found (test)"}


@pytest.fixture
def open_stream(pg_stack: Stack, campaign: Campaign) -> Iterator[str]:
    spec = session_of(campaign.rig, campaign.rig.state(STATE)).to_dict()
    spec["label"] = f"refusals-{time.monotonic_ns()}"
    with pg_stack.client() as c:
        r = c.post(f"/api/v1/campaigns/{campaign.id}/streams", json=spec, headers=pg_stack.auth)
        assert r.status_code == 201, r.text
        sid = str(r.json()["id"])
        yield sid
        c.delete(f"/api/v1/sessions/{sid}", headers=pg_stack.auth)


def test_bad_measurements_are_refused_naming_the_item(pg_stack: Stack, open_stream: str) -> None:
    sid = open_stream
    url = f"/api/v1/sessions/{sid}/measurements"
    good = {
        "revolution": 0,
        "azimuth_index": 1,
        "points": {
            "uv_left": [[10.0, 20.0]],
            "uv_right": [[11.0, 20.0]],
            "xyz_rig_mm": [[0.0, 0.0, 1000.0]],
            "residual_px": [0.1],
            "cov_mm2": [[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]],
            "sigma_px": [[0.05, 0.05]],
            "rejected": {},
            "cov_calib_mm2": None,
        },
    }
    bad_shape = {**good, "azimuth_index": 2, "points": {**good["points"], "cov_mm2": [[1.0, 0, 0]]}}
    cases = [
        ({"frames": [good, bad_shape]}, "frames[1] (revolution 0, azimuth 2): points.cov_mm2: has shape"),
        (
            {"frames": [{**good, "azimuth_index": 18}]},
            "frames[0] (revolution 0, azimuth 18): azimuth_index is out",
        ),
        ({"frames": [{**good, "points": None}]}, "needs exactly one of 'points'"),
        ({"frames": [good, good]}, "frames[1] (revolution 0, azimuth 1): the same pair as frames[0]"),
        ({"frames": [{**good, "crops": [{"side": "top", "x": 0, "y": 0, "png": ""}]}]}, "crops[0]: side"),
        (
            {"frames": [{**good, "crops": [{"side": "left", "x": 0, "y": 0, "png": "bm90IGEgcG5n"}]}]},
            "not a PNG",
        ),
        (
            {"frames": [_error_item(0, a % 18) for a in range(501)]},
            "at most 500 (FLAPSCOPE_MAX_MEASUREMENTS)",
        ),
        ({"frames": []}, "frames: must be a non-empty list"),
        ({"frames": [good], "extra": 1}, "unknown field(s) 'extra'"),
    ]
    with pg_stack.client() as c:
        for body, want in cases:
            r = c.post(url, json=body, headers=pg_stack.auth)
            assert r.status_code == 422, (want, r.status_code, r.text)
            assert want in r.json()["detail"], (want, r.json()["detail"])
        # Nothing of a refused batch was kept.
        assert c.get(f"/api/v1/sessions/{sid}/frames", headers=pg_stack.auth).json() == []
        # Accepted, then the same batch again: unchanged; a new item for the slot replaces it.
        r = c.post(url, json={"frames": [good, _error_item(0, 3)]}, headers=pg_stack.auth)
        assert r.status_code == 202, r.text
        assert (r.json()["accepted"], r.json()["replaced"], r.json()["unchanged"]) == (2, 0, 0)
        r = c.post(url, json={"frames": [good, _error_item(0, 3)]}, headers=pg_stack.auth)
        assert (r.json()["accepted"], r.json()["replaced"], r.json()["unchanged"]) == (0, 0, 2)
        r = c.post(url, json={"frames": [{**good, "azimuth_index": 3}]}, headers=pg_stack.auth)
        assert (r.json()["accepted"], r.json()["replaced"], r.json()["unchanged"]) == (0, 1, 0)
        frames = c.get(f"/api/v1/sessions/{sid}/frames", headers=pg_stack.auth).json()
        assert [(f["azimuth_index"], f["status"], f["n_points"]) for f in frames] == [
            (1, "measured", 1),
            (3, "measured", 1),
        ]
        # Too large a body: refused before it is read whole.
        big = json.dumps({"frames": [good], "pad": "x" * (17 * 1024 * 1024)})
        r = c.post(url, content=big, headers={**pg_stack.auth, "Content-Type": "application/json"})
        assert r.status_code == 413, r.text
        # The live view of a session whose revolutions are not complete: nothing yet.
        view = _live(pg_stack, sid).json()
        assert view["revolutions"] == [] and view["open"] is True
        r = _live(pg_stack, sid, revolutions=10_000)
        assert r.status_code == 422 and "FLAPSCOPE_LIVE_REVOLUTIONS" in r.json()["detail"]


def test_a_folder_being_written_is_streamed_pair_by_pair(
    pg_stack: Stack, campaign: Campaign, tmp_path: Path
) -> None:
    """The folder source: the reference's own frames copied in one by one (right image first, the
    left one written in two halves) while `stream` runs in one process, END written last;
    streamed as a measurement session they fly where the reference does: flap 0 within noise.
    The rendered reference lacks a pair (the campaign's dropped frames): every revolution is
    fitted live all the same, the missing pair counted."""
    import shutil

    from backend.stream_client import folder_pairs, stream
    from backend.upload_client import Client

    src = campaign.root / "sessions" / campaign.rig.reference.label
    dst = tmp_path / "acquisition"
    (dst / "left").mkdir(parents=True)
    (dst / "right").mkdir()
    names = sorted(p.name for p in (src / "left").iterdir())

    def write() -> None:
        for name in names:
            shutil.copy(src / "right" / name, dst / "right" / name)
            data = (src / "left" / name).read_bytes()
            with (dst / "left" / name).open("wb") as fh:
                fh.write(data[: len(data) // 2])
                fh.flush()
                time.sleep(0.02)
                fh.write(data[len(data) // 2 :])
        (dst / "END").write_text("")

    import threading

    writer = threading.Thread(target=write)
    spec = session_of(campaign.rig, campaign.rig.state(STATE)).to_dict()
    spec["label"] = "folder-stream"
    with pg_stack.client() as c:
        r = c.post(f"/api/v1/campaigns/{campaign.id}/streams", json=spec, headers=pg_stack.auth)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
    writer.start()
    client = Client(pg_stack.base_url, pg_stack.token, backoff_s=0.2)
    report = stream(folder_pairs(dst, idle_s=30.0, settle_s=0.1), client, sid, campaign.id, workers=1)
    writer.join()
    assert (report.pairs, report.failed) == (len(names), 0)
    # The campaign drops a pair now and then (synth drop_rate): its revolution is fitted with
    # what it has once a later revolution's pair arrives, or when the session is closed.
    pg_stack.wait_jobs([report.closed_job or ""])
    view = _poll(pg_stack, sid, REF_REVS)
    n_az = campaign.rig.rotor.azimuths_per_rev
    assert sum(r["missing_frames"] for r in view["revolutions"]) == REF_REVS * n_az - len(names)
    for live in view["revolutions"]:
        assert live.get("error") is None, live
        flap = [a["station_flap_mm"] for a in live["azimuths"]]
        assert max(map(abs, flap)) < STATION_MM, flap


def test_a_dropped_link_loses_and_duplicates_no_pair(pg_stack: Stack, campaign: Campaign) -> None:
    """The link to the API is cut in the middle of a batch (every connection reset, nothing
    listening) and comes back a second later: the batch is sent again, the same bytes, until it
    is accepted; the session holds every pair once, each revolution fitted live."""
    import threading
    from urllib.parse import urlparse

    from support.tcp_proxy import TcpProxy

    from backend.stream_client import Synthetic, stream
    from backend.upload_client import Client

    api = urlparse(pg_stack.base_url)
    proxy = TcpProxy((api.hostname or "127.0.0.1", int(api.port or 80))).start(cut_after=150_000)

    def restore() -> None:
        proxy.was_cut.wait(120)
        time.sleep(1.0)
        proxy.start()

    spec = session_of(campaign.rig, campaign.rig.state(STATE)).to_dict()
    spec["label"] = "dropped-link"
    with pg_stack.client() as c:
        r = c.post(f"/api/v1/campaigns/{campaign.id}/streams", json=spec, headers=pg_stack.auth)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
    synthetic = Synthetic.parse(f"preset=small,seed=0,state={STATE},revolutions={REVS}")
    fixer = threading.Thread(target=restore)
    fixer.start()
    try:
        client = Client(proxy.url, pg_stack.token, backoff_s=0.2)
        report = stream(
            synthetic.pairs(), client, sid, campaign.id, synthetic=synthetic, workers=1, close=False
        )
    finally:
        fixer.join()
        proxy.stop()
    assert proxy.was_cut.is_set()
    assert report.resent >= 1, report
    assert (report.pairs, report.failed) == (REVS * 18, 0)
    with pg_stack.client() as c:
        frames = c.get(f"/api/v1/sessions/{sid}/frames", headers=pg_stack.auth).json()
    assert sorted((f["revolution"], f["azimuth_index"]) for f in frames) == [
        (r, a) for r in range(REVS) for a in range(18)
    ]
    view = _poll(pg_stack, sid, REVS)
    assert [r["revolution"] for r in view["revolutions"]] == list(range(REVS))
    assert all(r.get("error") is None and r["missing_frames"] == 0 for r in view["revolutions"])


def test_a_campaign_without_a_scene_gets_the_clients(
    pg_stack: Stack, campaign: Campaign, tmp_path: Path
) -> None:
    """A campaign uploaded with no session has no scene: stage1 is a 409 saying so, the stream
    client measures it from its first pairs and sends it with its first batch, the server keeps
    it; a reference session streamed so is fitted as an uploaded one is (its hub frame)."""
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        spec = json.loads((campaign.root / "campaign.json").read_text())
        spec["name"] = "no-scene"
        zf.writestr("campaign.json", json.dumps(spec))
        zf.write(campaign.root / "calibration.json", "calibration.json")
    with pg_stack.client() as c:
        r = c.post(
            "/api/v1/campaigns",
            content=buf.getvalue(),
            headers={"Content-Type": "application/zip", **pg_stack.auth},
        )
        assert r.status_code == 201, r.text
        cid = r.json()["id"]
        r = c.get(f"/api/v1/campaigns/{cid}/stage1", headers=pg_stack.auth)
        assert r.status_code == 409 and "scene" in r.json()["detail"], r.text
    ref = campaign.rig.reference
    sj = tmp_path / "session.json"
    sj.write_text(json.dumps({**session_of(campaign.rig, ref).to_dict(), "campaign": "no-scene"}))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flapscope.cli",
            "stream",
            f"synthetic:preset=small,seed=0,state={ref.label},revolutions=1",
            "--server",
            pg_stack.base_url,
            "--token",
            pg_stack.token,
            "--campaign",
            cid,
            "--session-json",
            str(sj),
            "--workers",
            "1",
            "--json",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert report["scene_measured_here"] is True and report["pairs"] == 18
    pg_stack.wait_jobs([report["closed_job"]])
    with pg_stack.client() as c:
        stage1 = c.get(f"/api/v1/campaigns/{cid}/stage1", headers=pg_stack.auth)
        assert stage1.status_code == 200 and stage1.json()["scene"], stage1.text
        s = c.get(f"/api/v1/sessions/{report['session_id']}", headers=pg_stack.auth).json()
        assert s["status"] == "succeeded", s
        hub = c.get(f"/api/v1/sessions/{report['session_id']}/hub_residuals", headers=pg_stack.auth)
        assert hub.status_code == 200, hub.text
        live = c.get(f"/api/v1/sessions/{report['session_id']}/live", headers=pg_stack.auth).json()
        assert live["revolutions"] == [] and "reference" in live["waiting"]
        c.delete(f"/api/v1/campaigns/{cid}", headers=pg_stack.auth)
