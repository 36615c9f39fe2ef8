"""The live stream routes in process (SQLite, tasks recorded): what stage 1 needs, batches of
measured pairs and the revolutions they complete, replacements, the live view's ETag."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, zip_folder

LIVE = "flapscope.live_fit"


def _campaign(api: Api, tmp_path: Path) -> str:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def _open(api: Api, cid: str) -> tuple[str, int]:
    sj = labelled("s1")
    sj["frames"] = []
    r = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth)
    assert r.status_code == 201, r.text
    return str(r.json()["id"]), int(sj["azimuths_per_rev"])


def _failed(rev: int, az: int) -> dict[str, Any]:
    return {"revolution": rev, "azimuth_index": az, "error": f"no marker in r{rev} a{az}"}


def test_each_completed_revolution_queues_its_live_fit(api: Api, tmp_path: Path) -> None:
    cid = _campaign(api, tmp_path)
    sid, m = _open(api, cid)
    api.recorder.sent.clear()
    url = f"/api/v1/sessions/{sid}/measurements"
    # Revolution 0 in two batches, then revolution 1 in one with revolution 2's first pair.
    r = api.client.post(url, json={"frames": [_failed(0, a) for a in range(m - 1)]}, headers=api.auth)
    assert r.status_code == 202, r.text
    assert r.json()["complete"] == []
    r = api.client.post(url, json={"frames": [_failed(0, m - 1)]}, headers=api.auth)
    assert r.json()["complete"] == [0]
    r = api.client.post(
        url, json={"frames": [*(_failed(1, a) for a in range(m)), _failed(2, 0)]}, headers=api.auth
    )
    assert r.json()["complete"] == [1]
    assert [(t.name, t.args[1]) for t in api.recorder.sent] == [(LIVE, 0), (LIVE, 1)]
    frames = api.client.get(f"/api/v1/sessions/{sid}/frames").json()
    assert len(frames) == 2 * m + 1 and {f["status"] for f in frames} == {"failed"}
    # Revolution 2 a pair short: revolution 3's first pair closes it, once (its live fit is kept).
    api.recorder.sent.clear()
    r = api.client.post(url, json={"frames": [_failed(2, a) for a in range(1, m - 1)]}, headers=api.auth)
    assert r.json()["complete"] == []
    r = api.client.post(url, json={"frames": [_failed(3, 0)]}, headers=api.auth)
    assert r.json()["complete"] == [2]
    # Closing fits every revolution the live view lacks (here none ran: all four).
    r = api.client.post(f"/api/v1/sessions/{sid}/close", headers=api.auth)
    assert r.status_code == 202
    live = [t.args[1] for t in api.recorder.sent if t.name == LIVE]
    assert live == [2, 0, 1, 2, 3]


def test_stage1_says_what_is_missing(api: Api, tmp_path: Path) -> None:
    cid = _campaign(api, tmp_path)
    r = api.client.get(f"/api/v1/campaigns/{cid}/stage1")
    assert r.status_code == 409 and "scene" in r.json()["detail"]
    r = api.client.get(f"/api/v1/campaigns/{cid}/stage1", params={"scene": "optional"})
    assert r.status_code == 200, r.text
    assert r.json()["scene"] is None and r.json()["calibration"]
    assert api.client.get(f"/api/v1/campaigns/{'0' * 32}/stage1").status_code == 404
    drain(api)
