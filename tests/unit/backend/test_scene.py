"""The platform measures every frame of a campaign with the scene of its reference session's
first frames, as `flapscope process` does: once per calibration, kept with it, with the
doctor's check shown on the campaign. A measurement session that comes before any reference
(uploaded or streamed) keeps its frames unmeasured until the reference's first frames give
the scene, then is measured and ends by itself; a reference whose frames show nothing fails,
saying so, and fails the sessions that waited on it.

SQLite, the stand-in pipeline (fake_pipeline.py: its "scene" is measured from the probed
frames that are not black) and tasks run in this process (support.platform.drain).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, zip_folder

from flapscope.formats.images import encode_png

WAITING_SCENE = "waiting_reference_frames"


def grey(level: int) -> bytes:
    return encode_png(np.full((48, 64), level, dtype=np.uint8))


def folder(tmp_path: Path, label: str, role: str, level: int) -> Path:
    out = write_campaign_folder(tmp_path / f"b-{label}", sessions={label: labelled(label, role)})
    session = out / "sessions" / label
    for p in session.rglob("*.png"):
        p.write_bytes(grey(level))
    return session


def empty_campaign(api: Api, tmp_path: Path) -> str:
    r = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c", sessions={})))
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def put(api: Api, sid: str, rev: int, az: int, level: int) -> None:
    files = {"left": ("l.png", grey(level), "image/png"), "right": ("r.png", grey(level), "image/png")}
    r = api.client.put(f"/api/v1/sessions/{sid}/frames/{rev}/{az}", files=files, headers=api.auth)
    assert r.status_code == 202, r.text


def test_a_stream_before_any_reference_waits_for_its_scene_then_finishes(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    cid = empty_campaign(api, tmp_path)
    sj = labelled("s1")
    sj["frames"] = []
    r = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    for rev in range(2):
        for az in range(3):
            put(api, sid, rev, az, 45)
    drain(api)
    job = api.client.get(f"/api/v1/sessions/{sid}").json()["job"]
    assert (job["status"], job["stage"], job["reason_code"]) == ("running", WAITING_SCENE, "no_reference")
    assert fake_pipeline.CALLS["measure"] == 0
    # Closed while it waits: it stays waiting (nothing to fit yet) instead of measuring.
    assert api.client.post(f"/api/v1/sessions/{sid}/close", headers=api.auth).status_code == 202
    drain(api)
    assert api.client.get(f"/api/v1/sessions/{sid}").json()["job"]["stage"] == WAITING_SCENE

    r = api.post_zip(
        f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder(tmp_path, "ref", "reference", 20))
    )
    assert r.status_code == 202, r.text
    drain(api)
    s = api.client.get(f"/api/v1/sessions/{sid}").json()
    assert (s["status"], s["job"]["status"], s["job"]["stage"]) == ("succeeded", "succeeded", "done")
    assert s["frames"]["measured"] == 6 and fake_pipeline.CALLS["measure"] == 6 + 6
    flap = api.client.get(f"/api/v1/sessions/{sid}/flap").json()
    assert {r["flap_mm"] for r in flap} == {25 * 580 / 1000, 25 * 670 / 1000}
    # The scene and the check are kept with the calibration and shown with the campaign.
    cal = api.client.get(f"/api/v1/campaigns/{cid}").json()["calibration"]
    assert cal["scene"] == {"format": "flapscope.scene/1", "source": "6 frames"}
    assert cal["doctor"]["session"] == "ref" and cal["doctor"]["ok"] is True


def test_a_reference_showing_nothing_fails_and_so_do_the_sessions_that_waited(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    cid = empty_campaign(api, tmp_path)
    r = api.post_zip(
        f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder(tmp_path, "m1", "measurement", 50))
    )
    m1 = r.json()
    drain(api)
    bad = api.post_zip(
        f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder(tmp_path, "ref", "reference", 0))
    ).json()
    drain(api)
    ref_job = api.client.get(f"/api/v1/jobs/{bad['job_id']}").json()
    assert ref_job["status"] == "failed"
    assert (
        "the scene (marker sizes, depths) could not be measured from reference session 'ref'"
        in ref_job["error"]
    )
    job = api.client.get(f"/api/v1/jobs/{m1['job_id']}").json()
    assert (job["status"], job["reason_code"]) == ("failed", "reference_failed")
    assert job["error"].startswith("the campaign's reference session 'ref' failed: ")
    cal = api.client.get(f"/api/v1/campaigns/{cid}").json()["calibration"]
    assert cal["scene"] is None and cal["doctor"]["ok"] is False
    # A good reference replaces it: the scene is measured from it and m1 is measured and fitted.
    r = api.post_zip(
        f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder(tmp_path, "ref", "reference", 20))
    )
    assert r.status_code == 202, r.text
    drain(api)
    assert api.client.get(f"/api/v1/jobs/{m1['job_id']}").json()["status"] == "succeeded"
    assert api.client.get(f"/api/v1/campaigns/{cid}").json()["calibration"]["scene"]["source"] == "6 frames"
