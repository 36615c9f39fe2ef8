"""Streamed sessions: open, PUT pairs as the rig takes them, provisional flap per
revolution, idempotent repeats, refusals of bad pairs, close -> final fit."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.formats import CALIBRATION_IMAGES, labelled, write_campaign_folder
from support.platform import Api, drain, make_api, zip_folder

from flapscope.formats import write_json
from flapscope.formats.images import encode_png

FIT = "flapscope.fit_session"


def grey(level: int, shape: tuple[int, int] = (48, 64)) -> bytes:
    return encode_png(np.full(shape, level, dtype=np.uint8))


def campaign_with_reference(api: Api, tmp_path: Path) -> str:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201
    return str(r.json()["id"])


def open_stream(api: Api, cid: str, label: str = "s1") -> str:
    sj = labelled(label)
    sj["frames"] = []
    r = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth)
    assert r.status_code == 201, r.text
    assert r.json()["label"] == label
    return str(r.json()["id"])


def put(api: Api, sid: str, rev: int, az: int, left: bytes, right: bytes | None = None) -> Any:
    files = {
        "left": ("l.png", left, "image/png"),
        "right": ("r.png", right if right is not None else left, "image/png"),
    }
    return api.client.put(f"/api/v1/sessions/{sid}/frames/{rev}/{az}", files=files, headers=api.auth)


def test_a_stream_grows_its_flap_table_and_closes(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    cid = campaign_with_reference(api, tmp_path)
    drain(api)  # the reference (level 30) is fitted
    sid = open_stream(api, cid)
    s = api.client.get(f"/api/v1/sessions/{sid}").json()
    assert (s["status"], s["streaming"], s["open"], s["job"]["stage"]) == (
        "processing",
        True,
        True,
        "streaming",
    )
    for az in range(3):
        r = put(api, sid, 0, az, grey(35))
        assert r.status_code == 202, r.text
        assert r.json() == {
            "session_id": sid,
            "revolution": 0,
            "azimuth_index": az,
            "replaced": False,
            "status": "pending",
        }
    ran = drain(api)
    assert ran.count(FIT) == 1  # revolution 0 complete: one provisional fit
    s = api.client.get(f"/api/v1/sessions/{sid}").json()
    assert s["provisional"] is True and s["status"] == "processing"
    flap = api.client.get(f"/api/v1/sessions/{sid}/flap").json()
    assert {r["flap_mm"] for r in flap} == {5 * 580 / 1000, 5 * 670 / 1000}

    for az in range(3):
        assert put(api, sid, 1, az, grey(45)).status_code == 202
    drain(api)
    flap = api.client.get(f"/api/v1/sessions/{sid}/flap").json()
    assert {r["flap_mm"] for r in flap} == {10 * 580 / 1000, 10 * 670 / 1000}  # mean of 35 and 45, minus 30

    r = api.client.post(f"/api/v1/sessions/{sid}/close", headers=api.auth)
    assert r.status_code == 202
    job_id = r.json()["job_id"]
    assert api.client.post(f"/api/v1/sessions/{sid}/close", headers=api.auth).json() == {"job_id": job_id}
    drain(api)
    job = api.client.get(f"/api/v1/jobs/{job_id}").json()
    assert (job["status"], job["progress"], job["stage"]) == ("succeeded", 1.0, "done")
    s = api.client.get(f"/api/v1/sessions/{sid}").json()
    assert (s["status"], s["open"], s["provisional"]) == ("succeeded", False, False)
    assert s["frames"]["total"] == 6 and s["frames"]["revolutions"] == 2
    r = put(api, sid, 2, 0, grey(45))
    assert r.status_code == 409 and "is closed; it takes no more frames" in r.json()["detail"]


def test_a_repeated_put_replaces_the_pair_idempotently(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    cid = campaign_with_reference(api, tmp_path)
    drain(api)
    sid = open_stream(api, cid)
    assert put(api, sid, 0, 0, grey(35)).status_code == 202
    drain(api)
    files = set(api.storage_files())
    r = put(api, sid, 0, 0, grey(35))  # the same pair again: nothing to do
    assert r.status_code == 202 and r.json()["replaced"] is True and r.json()["status"] == "measured"
    assert api.recorder.sent == [] and set(api.storage_files()) == files
    pair = {"left": ("l.png", grey(60)), "right": ("r.png", grey(60))}
    # another pair for the same slot replaces the first
    r = api.client.put(f"/api/v1/sessions/{sid}/frames/0/0?time_s=0.25", files=pair, headers=api.auth)
    assert r.status_code == 202 and r.json()["replaced"] is True and r.json()["status"] == "pending"
    assert len(api.storage_files()) == len(files)  # the old pair's files are gone
    drain(api)
    frames = api.client.get(f"/api/v1/sessions/{sid}/frames").json()
    assert len(frames) == 1 and (frames[0]["status"], frames[0]["time_s"]) == ("measured", 0.25)


def test_bad_pairs_are_refused_and_nothing_is_kept(api: Api, tmp_path: Path) -> None:
    cid = campaign_with_reference(api, tmp_path)
    sid = open_stream(api, cid)
    before = api.storage_files()
    cases = [
        ((0, 3, grey(30), None), 422, "azimuth_index 3 is out of range: 0 to 2"),
        ((0, 0, b"not a png", None), 422, "left: cannot be decoded"),
        ((0, 0, grey(30), grey(30, (40, 64))), 422, "left is 64x48 but right is 64x40 pixels"),
        (
            (0, 0, grey(30, (10, 10)), None),
            422,
            "images are 10x10 pixels but the calibration's image_size is 64x48",
        ),
    ]
    for args, status, fragment in cases:
        r = put(api, sid, *args)
        assert r.status_code == status, r.text
        assert fragment in r.json()["detail"]
    r = api.client.put(
        f"/api/v1/sessions/{sid}/frames/0/0", files={"left": ("l.png", grey(30))}, headers=api.auth
    )
    assert r.status_code == 400 and "lacks the part(s) 'right'" in r.json()["detail"]
    r = api.client.put(f"/api/v1/sessions/{sid}/frames/0/0", content=grey(30), headers=api.auth)
    assert r.status_code == 415
    r = api.client.put(
        f"/api/v1/sessions/{sid}/frames/0/0",
        files={"left": ("l.png", grey(30)), "right": ("r.png", grey(30))},
    )
    assert r.status_code == 401
    assert api.storage_files() == before
    assert api.client.get(f"/api/v1/sessions/{sid}/frames").json() == []


def test_a_stream_opens_only_without_frames_and_closes_only_with_some(api: Api, tmp_path: Path) -> None:
    cid = campaign_with_reference(api, tmp_path)
    r = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=labelled("s1"), headers=api.auth)
    assert r.status_code == 422 and "a stream opens with none" in r.json()["detail"]
    r = api.client.post(
        f"/api/v1/campaigns/{cid}/streams", json={"format": "flapscope.session/1"}, headers=api.auth
    )
    assert r.status_code == 422 and "label: is required but missing" in r.json()["detail"]
    sid = open_stream(api, cid)
    r = api.client.post(f"/api/v1/sessions/{sid}/close", headers=api.auth)
    assert r.status_code == 409 and "has no frames yet" in r.json()["detail"]
    r = api.client.post(
        f"/api/v1/campaigns/{cid}/streams", json={**labelled("s1"), "frames": []}, headers=api.auth
    )
    assert r.status_code == 409 and "already has a session labelled 's1'" in r.json()["detail"]
    uploaded = api.client.get(f"/api/v1/campaigns/{cid}").json()["sessions"][0]["id"]
    r = api.client.post(f"/api/v1/sessions/{uploaded}/close", headers=api.auth)
    assert r.status_code == 409 and "uploaded whole, not opened as a stream" in r.json()["detail"]


def test_a_stream_is_refused_until_the_calibration_is_solved(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    root = write_campaign_folder(tmp_path / "c")
    (root / "calibration.json").unlink()
    write_json(root / "calibration-images.json", CALIBRATION_IMAGES)
    campaign = (root / "campaign.json").read_text().replace("calibration.json", "calibration-images.json")
    (root / "campaign.json").write_text(campaign)
    (root / "calib").mkdir()
    for side in ("left", "right"):
        (root / f"calib/{side}_00.png").write_bytes(grey(90))
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    sj = {**labelled("s1"), "frames": []}
    r = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth)
    assert r.status_code == 409
    assert "calibration is not solved yet" in r.json()["detail"]
    assert "try again when it is solved" in r.json()["detail"]
    drain(api)  # the stand-in cannot solve it: the calibration fails
    r = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth)
    assert r.status_code == 409
    assert "the campaign's calibration failed (the calibration could not be solved" in r.json()["detail"]
    assert api.client.get(f"/api/v1/campaigns/{cid}").json()["sessions"] == []
    doc = api.client.get("/openapi.json").json()
    described = doc["paths"]["/api/v1/campaigns/{campaign_id}/streams"]["post"]["responses"]["409"]
    assert "try again when it is solved" in described["description"]


def test_a_pair_over_the_frame_limit_names_its_setting(tmp_path: Path) -> None:
    for small in make_api(tmp_path / "small", max_frame_bytes=2000):
        sid = open_stream(small, campaign_with_reference(small, tmp_path))
        noise = np.random.default_rng(0).integers(0, 256, (48, 64), dtype=np.uint8)
        r = put(small, sid, 0, 0, encode_png(noise))  # two ~3 kB PNGs: over 2000 bytes
        assert r.status_code == 413
        # Refused by its Content-Length, before a byte of it is read.
        declared = int(r.request.headers["content-length"])
        assert declared > 2000
        assert r.json()["detail"] == (
            f"the frame pair is {declared} bytes, larger than the limit of 2000 bytes (FLAPSCOPE_MAX_FRAME_BYTES)"
        )


def test_a_failed_commit_of_a_half_changed_pair_keeps_the_committed_files(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    from backend.services import streaming

    cid = campaign_with_reference(api, tmp_path)
    drain(api)
    sid = open_stream(api, cid)
    assert put(api, sid, 0, 0, grey(35)).status_code == 202
    files = set(api.storage_files())
    platform = api.platform
    # The same left, a new right; then the commit fails.
    with pytest.raises(RuntimeError, match="the commit failed"), platform.database.transaction() as db:
        streaming.put_frame(db, platform.storage, platform.settings, sid, 0, 0, grey(35), grey(36))
        raise RuntimeError("the commit failed")
    assert set(api.storage_files()) == files  # the new right is gone, the committed left is not
    frames = api.client.get(f"/api/v1/sessions/{sid}/frames").json()
    assert len(frames) == 1
    drain(api)  # the committed pair still measures: both its files are there
    assert api.client.get(f"/api/v1/sessions/{sid}/frames").json()[0]["status"] == "measured"


def test_a_pair_is_decoded_while_no_write_lock_is_held(
    api: Api, tmp_path: Path, fake_pipeline: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sqlite3

    from backend.services import streaming

    cid = campaign_with_reference(api, tmp_path)
    sid = open_stream(api, cid)
    path = api.platform.database.engine.url.database or ""
    locks: list[str] = []  # could another writer take the lock while the pair was decoded?
    real = streaming.check_pair

    def probing(*args: Any) -> str | None:
        other = sqlite3.connect(path, timeout=0, isolation_level=None)
        try:
            other.execute("BEGIN IMMEDIATE")
            other.execute("ROLLBACK")
            locks.append("free")
        except sqlite3.OperationalError as exc:
            locks.append(str(exc))
        finally:
            other.close()
        return real(*args)

    monkeypatch.setattr(streaming, "check_pair", probing)
    assert put(api, sid, 0, 0, grey(35)).status_code == 202
    assert locks == ["free"]  # decoded once, before the write transaction began
    r = put(api, sid, 0, 1, b"not an image")
    assert r.status_code == 422 and "cannot be decoded" in r.json()["detail"]
    assert locks == ["free", "free"]
