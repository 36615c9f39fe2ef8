"""Memory bounded by settings, not by input: an image refused by its header before it is
decoded, each distinct image of an upload decoded once, a session.json refused by its frame
count before it is validated, a JSON file or body refused by its size, problem lists cut
short with a count, and upload bodies received on disk (the spool) and gone once the request
is done. (The API process's memory itself is read from /proc in
tests/integration/test_memory.py.)"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select
from support.formats import labelled, png_bytes, session_dict, write_campaign_folder
from support.platform import Api, make_api, zip_folder
from support.probes import blank_png

import backend.uploads
from backend import models


def assert_nothing_kept(api: Api) -> None:
    with api.platform.database.transaction() as db:
        assert db.scalar(select(func.count()).select_from(models.Campaign)) == 0
    assert api.storage_files() == []


@pytest.fixture(scope="module")
def huge_png() -> bytes:
    return blank_png(20_000, 20_000, bit_depth=16)  # 800 MB decoded, 780 kB as a file


def campaign(api: Api, tmp_path: Path) -> str:
    r = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c")))
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def session_zip(frames: list[dict[str, Any]], files: dict[str, bytes], label: str = "m1") -> bytes:
    sj = {**labelled(label), "frames": frames}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("session.json", json.dumps(sj))
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


def frame(rev: int, az: int, left: str = "l.png", right: str = "r.png") -> dict[str, Any]:
    return {"revolution": rev, "azimuth_index": az, "left": left, "right": right}


def test_an_image_too_large_is_refused_by_its_header_before_it_is_decoded(
    api: Api, tmp_path: Path, huge_png: bytes, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cv2

    cid = campaign(api, tmp_path)
    before = api.storage_files()
    decoded = []
    real = cv2.imdecode
    monkeypatch.setattr(cv2, "imdecode", lambda *a: decoded.append(1) or real(*a))
    data = session_zip([frame(0, 0, "l.png", "r.png")], {"l.png": huge_png, "r.png": png_bytes()})
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", data)
    assert r.status_code == 422, r.text
    assert (
        "session.json: revolution 0, azimuth 0 left: is 20000 x 20000 pixels (400000000 in all, by its "
        "header); at most 16777216 pixels are accepted (FLAPSCOPE_MAX_IMAGE_PIXELS)"
    ) in r.json()["detail"]
    assert len(decoded) == 1  # the right image only: the left one never reached the decoder
    assert api.storage_files() == before


def test_a_streamed_pair_too_large_is_refused_by_its_header(
    api: Api, tmp_path: Path, huge_png: bytes
) -> None:
    cid = campaign(api, tmp_path)
    sj = {**labelled("s1"), "frames": []}
    sid = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth).json()["id"]
    files = {"left": ("l.png", huge_png, "image/png"), "right": ("r.png", huge_png, "image/png")}
    r = api.client.put(f"/api/v1/sessions/{sid}/frames/0/0", files=files, headers=api.auth)
    assert r.status_code == 422
    assert "revolution 0, azimuth 0 left: is 20000 x 20000 pixels" in r.json()["detail"]
    assert api.client.get(f"/api/v1/sessions/{sid}").json()["frames"]["total"] == 0


def test_frames_that_all_name_one_pair_decode_it_once_and_store_it_once(
    api: Api, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cid = campaign(api, tmp_path)
    calls: list[int] = []
    real = backend.uploads.image_size
    monkeypatch.setattr(backend.uploads, "image_size", lambda *a: calls.append(1) or real(*a))
    frames = [frame(r, a) for r in range(300) for a in range(3)]
    r = api.post_zip(
        f"/api/v1/campaigns/{cid}/sessions", session_zip(frames, {"l.png": png_bytes(), "r.png": png_bytes()})
    )
    assert r.status_code == 202, r.text
    assert len(calls) == 2  # 900 frames, two distinct images: each decoded once
    sid = r.json()["id"]
    files = [k for k in api.storage_files() if f"/sessions/{sid}/files/" in k]
    assert sorted(k.rsplit("/", 1)[1] for k in files) == ["l.png", "r.png"]
    assert api.client.get(f"/api/v1/sessions/{sid}").json()["frames"]["total"] == 900


@pytest.fixture
def small_api(tmp_path: Path) -> Iterator[Api]:
    yield from make_api(tmp_path / "small", max_session_frames=100, max_json_bytes=20_000)


def test_a_session_with_more_frames_than_the_limit_is_refused_before_it_is_validated(
    small_api: Api, tmp_path: Path
) -> None:
    cid = campaign(small_api, tmp_path)
    before = small_api.storage_files()
    # 101 frames that each fail validation (no images in the bundle): counted, never listed.
    frames = [frame(0, a % 3, f"l{a}.png", f"r{a}.png") for a in range(101)]
    r = small_api.post_zip(f"/api/v1/campaigns/{cid}/sessions", session_zip(frames, {}))
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "the session archive: session.json: frames: lists 101 frames; a session may have at most 100 "
        "(FLAPSCOPE_MAX_SESSION_FRAMES): split it into several sessions"
    )
    assert small_api.storage_files() == before


def test_a_json_file_or_body_over_the_limit_is_refused_by_its_size(small_api: Api, tmp_path: Path) -> None:
    cid = campaign(small_api, tmp_path)
    sj = {**session_dict(), "frames": [], "notes": "x" * 30_000}
    r = small_api.post_zip(f"/api/v1/campaigns/{cid}/sessions", _zip_json(sj))
    assert r.status_code == 413
    assert (
        "entry 'session.json' is 30" in r.json()["detail"]
        and "(FLAPSCOPE_MAX_JSON_BYTES)" in r.json()["detail"]
    )
    r = small_api.client.post(
        f"/api/v1/campaigns/{cid}/streams",
        content=json.dumps(sj).encode(),
        headers={"Content-Type": "application/json", **small_api.auth},
    )
    assert r.status_code == 413
    assert r.json()["detail"].endswith("larger than the limit of 20000 bytes (FLAPSCOPE_MAX_JSON_BYTES)")


def _zip_json(obj: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("session.json", json.dumps(obj))
    return buf.getvalue()


def test_a_long_list_of_problems_is_cut_short_with_a_count(api: Api, tmp_path: Path) -> None:
    cid = campaign(api, tmp_path)
    frames = [frame(r, a, f"l{r}_{a}.png", f"r{r}_{a}.png") for r in range(100) for a in range(3)]
    files = {f"l{r}_{a}.png": b"not an image" for r in range(100) for a in range(3)}
    files.update({f"r{r}_{a}.png": png_bytes() for r in range(100) for a in range(3)})
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", session_zip(frames, files))
    assert r.status_code == 422
    body = r.json()
    assert body["detail"].startswith("the session fails validation, 300 problem(s): ")
    assert body["detail"].endswith("; ... and 290 more problem(s) not listed")  # ten named in the detail
    assert len(body["issues"]) == 51
    assert body["issues"][0] == "session.json: frames[0].left: 'l0_0.png' is not a PNG or TIFF image"
    assert body["issues"][-1] == "... and 250 more problem(s) not listed"
    assert len(r.content) < 10_000


def test_an_upload_is_received_on_disk_and_its_spool_file_goes_when_it_is_done(
    api: Api, tmp_path: Path
) -> None:
    spool = api.platform.settings.resolved_spool_dir
    data = zip_folder(write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")}))
    # Multipart, with another part before the archive (a browser form's field): not kept.
    r = api.client.post(
        "/api/v1/campaigns",
        data={"note": "from the rig"},
        files={"file": ("c.zip", data, "application/zip")},
        headers=api.auth,
    )
    assert r.status_code == 201, r.text
    archive = next(k for k in api.storage_files() if k.endswith(f"campaigns/{r.json()['id']}/archive.zip"))
    assert api.platform.storage.get(archive) == data  # the part's bytes exactly, not the body's
    with api.platform.database.transaction() as db:
        row = db.get(models.Campaign, r.json()["id"])
        assert row is not None and row.archive_sha256 == hashlib.sha256(data).hexdigest()
    assert list(spool.iterdir()) == []
    r = api.post_zip("/api/v1/campaigns", b"PK\x03\x04 not really a zip")
    assert r.status_code == 400
    assert list(spool.iterdir()) == []


def test_a_multipart_body_cut_short_is_refused(api: Api) -> None:
    body = b'--B\r\nContent-Disposition: form-data; name="file"; filename="c.zip"\r\n\r\nPK\x03\x04 and then nothing'
    r = api.client.post(
        "/api/v1/campaigns",
        content=body,
        headers={"Content-Type": "multipart/form-data; boundary=B", **api.auth},
    )
    assert r.status_code == 400
    assert r.json()["detail"] == "the multipart body ends before its closing boundary"
    assert_nothing_kept(api)
