"""Bad uploads are refused whole: a 4xx whose detail says what is wrong, and nothing kept.

Each test sends one class of bad input (the issue's list) and checks the status, the
message, and that no row (but the test's token) and no stored file were left behind.
"""

from __future__ import annotations

import io
import json
import stat
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select
from support.formats import labelled, session_dict, write_campaign_folder
from support.platform import Api, make_api, zip_folder

from backend import models
from flapscope.formats.images import encode_png

TABLES = [
    models.Campaign,
    models.Calibration,
    models.Session,
    models.Frame,
    models.FramePoints,
    models.FlapRow,
    models.CampaignResult,
    models.Fit,
    models.Job,
]


def assert_nothing_kept(api: Api) -> None:
    with api.platform.database.transaction() as db:
        counts = {m.__tablename__: db.scalar(select(func.count()).select_from(m)) for m in TABLES}
    assert counts == {m.__tablename__: 0 for m in TABLES}
    assert api.storage_files() == []


def campaign_zip(tmp_path: Path) -> bytes:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    return zip_folder(root)


def zip_of(entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in entries:
            zf.writestr(info, data)
    return buf.getvalue()


def refused(api: Api, data: bytes, status: int, *fragments: str, path: str = "/api/v1/campaigns") -> None:
    r = api.post_zip(path, data)
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    for fragment in fragments:
        assert fragment in detail
    assert_nothing_kept(api)


def test_a_body_that_is_not_a_zip_is_refused(api: Api) -> None:
    refused(api, b"this is not an archive", 400, "is not a zip archive")


def test_an_empty_body_is_refused(api: Api) -> None:
    refused(api, b"", 400, "is empty")


def test_an_entry_leaving_its_folder_is_refused(api: Api, tmp_path: Path) -> None:
    good = zipfile.ZipFile(io.BytesIO(campaign_zip(tmp_path)))
    entries = [(n, good.read(n)) for n in good.namelist()] + [("sessions/../../evil.txt", b"x")]
    refused(api, zip_of(entries), 400, "leaves its folder ('..')")


def test_an_absolute_entry_is_refused(api: Api, tmp_path: Path) -> None:
    good = zipfile.ZipFile(io.BytesIO(campaign_zip(tmp_path)))
    entries = [(n, good.read(n)) for n in good.namelist()] + [(zipfile.ZipInfo("/etc/evil"), b"x")]
    refused(api, zip_of(entries), 400, "is an absolute path")


def test_a_symlink_entry_is_refused(api: Api, tmp_path: Path) -> None:
    good = zipfile.ZipFile(io.BytesIO(campaign_zip(tmp_path)))
    link = zipfile.ZipInfo("sessions/ref/link.png")
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    entries = [(n, good.read(n)) for n in good.namelist()] + [(link, b"/etc/passwd")]
    refused(api, zip_of(entries), 400, "'sessions/ref/link.png' is a symbolic link")


@pytest.fixture
def strict_api(tmp_path: Path) -> Iterator[Api]:
    """Limits small enough to trip with small archives."""
    yield from make_api(
        tmp_path / "strict",
        max_zip_entries=10,
        max_entry_bytes=200_000,
        max_uncompressed_bytes=300_000,
        max_compression_ratio=50.0,
        ratio_check_min_bytes=10_000,
    )


def test_too_many_entries_are_refused(strict_api: Api) -> None:
    data = zip_of([(f"f{i}.txt", b"x") for i in range(11)])
    refused(strict_api, data, 400, "has 11 entries; at most 10", "FLAPSCOPE_MAX_ZIP_ENTRIES")


def test_an_entry_too_large_uncompressed_is_refused(strict_api: Api) -> None:
    noise = np.random.default_rng(0).integers(0, 256, 250_000, dtype=np.uint8).tobytes()
    refused(
        strict_api, zip_of([("campaign.json", noise)]), 400, "250000 bytes uncompressed", "MAX_ENTRY_BYTES"
    )


def test_an_archive_too_large_uncompressed_is_refused(strict_api: Api) -> None:
    rng = np.random.default_rng(1)
    parts = [(f"p{i}.bin", rng.integers(0, 256, 150_000, dtype=np.uint8).tobytes()) for i in range(3)]
    refused(strict_api, zip_of(parts), 400, "inflates to more than 300000 bytes")


def test_a_zip_bomb_ratio_is_refused(strict_api: Api) -> None:
    # 190 kB of zeros deflate to a few hundred bytes: a ratio far above 50.
    refused(strict_api, zip_of([("campaign.json", bytes(190_000))]), 400, "inflates", "zip bomb")


def test_an_entry_that_lies_about_its_size_is_refused(api: Api, tmp_path: Path) -> None:
    data = bytearray(zip_of([("campaign.json", b"{" + b" " * 5000 + b"}")]))
    # Shrink the declared uncompressed size in both headers: the data inflates past it.
    zf = zipfile.ZipFile(io.BytesIO(bytes(data)))
    info = zf.infolist()[0]
    real = info.file_size.to_bytes(4, "little")
    assert bytes(data).count(real) >= 2
    data = bytearray(bytes(data).replace(real, (10).to_bytes(4, "little")))
    refused(api, bytes(data), 400, "cannot be read")


def test_a_campaign_that_fails_validation_is_refused_with_every_issue(api: Api, tmp_path: Path) -> None:
    bad = session_dict()
    bad["label"] = "ref"
    bad["role"] = "sideways"
    del bad["rotor_speed_rpm"]
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": bad})
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 422
    body = r.json()
    assert "the campaign fails validation, 2 problem(s)" in body["detail"]
    assert any("rotor_speed_rpm: is required but missing" in i for i in body["issues"])
    assert any("role" in i and "sideways" in i for i in body["issues"])
    assert_nothing_kept(api)


def test_an_image_that_does_not_decode_is_refused(api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    (root / "sessions/ref/left/r0001_a02.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    refused(api, zip_folder(root), 422, "revolution 1, azimuth 2 left: cannot be decoded")


def test_a_pair_of_different_sizes_is_refused(api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    (root / "sessions/ref/right/r0000_a01.png").write_bytes(encode_png(np.zeros((40, 64), np.uint8)))
    refused(api, zip_folder(root), 422, "left is 64x48 but right is 64x40 pixels")


def test_images_of_another_size_than_the_calibration_are_refused(api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    other = encode_png(np.zeros((50, 70), np.uint8))
    for side in ("left", "right"):
        (root / f"sessions/ref/{side}/r0000_a00.png").write_bytes(other)
    refused(api, zip_folder(root), 422, "images are 70x50 pixels but the calibration's image_size is 64x48")


def test_a_missing_token_is_refused(api: Api, tmp_path: Path) -> None:
    r = api.client.post(
        "/api/v1/campaigns", content=campaign_zip(tmp_path), headers={"Content-Type": "application/zip"}
    )
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    assert "missing token" in r.json()["detail"]
    assert_nothing_kept(api)


def test_a_wrong_token_is_refused(api: Api, tmp_path: Path) -> None:
    r = api.client.post(
        "/api/v1/campaigns",
        content=campaign_zip(tmp_path),
        headers={"Content-Type": "application/zip", "Authorization": "Bearer fst_not-a-token"},
    )
    assert r.status_code == 401
    assert "token not recognised" in r.json()["detail"]
    assert_nothing_kept(api)


def test_a_multipart_upload_without_a_file_part_is_refused(api: Api, tmp_path: Path) -> None:
    r = api.client.post(
        "/api/v1/campaigns", files={"archive": ("c.zip", campaign_zip(tmp_path))}, headers=api.auth
    )
    assert r.status_code == 400
    assert "no part named 'file' (parts: archive)" in r.json()["detail"]
    assert_nothing_kept(api)


def test_another_content_type_is_refused(api: Api) -> None:
    r = api.client.post(
        "/api/v1/campaigns", content=b"{}", headers={"Content-Type": "application/json", **api.auth}
    )
    assert r.status_code == 415
    assert "multipart/form-data with a part named 'file'" in r.json()["detail"]


def test_a_body_over_the_upload_limit_is_refused(tmp_path: Path) -> None:
    for small in make_api(tmp_path / "small", max_upload_bytes=1000):
        r = small.post_zip("/api/v1/campaigns", campaign_zip(tmp_path))
        assert r.status_code == 413
        assert "larger than the limit of 1000 bytes" in r.json()["detail"]
        assert_nothing_kept(small)


def test_a_bad_session_upload_leaves_the_campaign_as_it_was(api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c")
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201
    cid = r.json()["id"]
    before = api.storage_files()
    folder = write_campaign_folder(tmp_path / "s", sessions={"m1": labelled("m1")}) / "sessions" / "m1"
    (folder / "left/r0000_a00.png").write_bytes(b"not an image at all")
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder))
    assert r.status_code == 422
    assert "frames[0].left: 'left/r0000_a00.png' is not a PNG or TIFF image" in r.json()["detail"]
    assert api.storage_files() == before
    assert api.client.get(f"/api/v1/campaigns/{cid}").json()["sessions"] == []


def test_a_session_of_another_campaign_is_refused(api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c")
    cid = api.post_zip("/api/v1/campaigns", zip_folder(root)).json()["id"]
    sj = labelled("m1")
    sj["campaign"] = "another-campaign"
    folder = write_campaign_folder(tmp_path / "s", sessions={"m1": sj}) / "sessions" / "m1"
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder))
    assert r.status_code == 422
    assert "'another-campaign' is not this campaign ('tunnel-2026-hover')" in r.json()["detail"]


CORRUPT_ENTRY = "sessions/ref/left/r0000_a00.png"


def corrupted(tmp_path: Path, how: str) -> bytes:
    """The campaign zip with one image entry damaged: its data, or its compression method."""
    good = zipfile.ZipFile(io.BytesIO(campaign_zip(tmp_path)))
    method = zipfile.ZIP_STORED if how == "crc" else zipfile.ZIP_DEFLATED
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for n in good.namelist():
            zf.writestr(n, good.read(n))
    data = bytearray(buf.getvalue())
    info = zipfile.ZipFile(io.BytesIO(bytes(data))).getinfo(CORRUPT_ENTRY)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    if how == "crc":  # one flipped byte in stored data: only the CRC-32 can tell
        data[start + info.compress_size // 2] ^= 0xFF
    elif how == "deflate":  # bytes that are no deflate stream (block type 3 is reserved)
        data[start : start + info.compress_size] = b"\xff" * info.compress_size
    else:  # compression method 99 in the central directory: zipfile has no decoder for it
        central = bytes(data).index(b"PK\x01\x02")
        while True:
            name_len = int.from_bytes(data[central + 28 : central + 30], "little")
            if data[central + 46 : central + 46 + name_len].decode() == CORRUPT_ENTRY:
                break
            extra_len = int.from_bytes(data[central + 30 : central + 32], "little")
            comment_len = int.from_bytes(data[central + 32 : central + 34], "little")
            central += 46 + name_len + extra_len + comment_len
        data[central + 10 : central + 12] = (99).to_bytes(2, "little")
    return bytes(data)


@pytest.mark.parametrize("how", ["crc", "deflate", "method"])
def test_a_corrupt_entry_is_refused(api: Api, tmp_path: Path, how: str) -> None:
    refused(api, corrupted(tmp_path, how), 400, f"entry {CORRUPT_ENTRY!r} is corrupt and cannot be read")


def with_json(data: bytes, name: str, change: Any) -> bytes:
    """The zip ``data`` with the JSON entry ``name`` changed by ``change(obj)``."""
    good = zipfile.ZipFile(io.BytesIO(data))
    entries: list[tuple[zipfile.ZipInfo | str, bytes]] = []
    for n in good.namelist():
        body = good.read(n)
        if n == name:
            obj = json.loads(body)
            change(obj)
            body = json.dumps(obj).encode()
        entries.append((n, body))
    return zip_of(entries)


def renamed(data: bytes, name: str) -> bytes:
    """The campaign zip with the campaign's name changed, in campaign.json and its session."""
    data = with_json(data, "campaign.json", lambda c: c.update(name=name))
    return with_json(data, "sessions/ref/session.json", lambda c: c.update(campaign=name))


def test_a_campaign_name_too_long_for_its_column_is_refused(api: Api, tmp_path: Path) -> None:
    data = renamed(campaign_zip(tmp_path), "n" * 201)
    refused(api, data, 422, "campaign.json: name: is 201 characters long; at most 200")


def test_a_nul_in_a_campaign_name_is_refused(api: Api, tmp_path: Path) -> None:
    data = renamed(campaign_zip(tmp_path), "tunnel\0")
    refused(api, data, 422, "campaign.json: name: contains a NUL character")


def test_a_nul_in_an_uploaded_session_label_is_refused(api: Api, tmp_path: Path) -> None:
    cid = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c"))).json()["id"]
    before = api.storage_files()
    folder = write_campaign_folder(tmp_path / "s", sessions={"m1": labelled("m1")}) / "sessions" / "m1"
    data = with_json(zip_folder(folder), "session.json", lambda s: s.update(label="m\0"))
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", data)
    assert r.status_code == 422, r.text
    assert "session.json: label: contains a NUL character" in r.json()["detail"]
    assert api.storage_files() == before


def test_a_session_file_inside_another_file_path_is_refused(api: Api, tmp_path: Path) -> None:
    data = campaign_zip(tmp_path)
    png = zipfile.ZipFile(io.BytesIO(data)).read("sessions/ref/left/r0000_a00.png")

    def nest(s: dict[str, Any]) -> None:
        s["frames"][1]["left"] = "left/r0000_a00.png/b.png"

    data = with_json(data, "sessions/ref/session.json", nest)
    data = zip_of([*zipfile_entries(data), ("sessions/ref/left/r0000_a00.png/b.png", png)])
    refused(
        api,
        data,
        422,
        "sessions/ref/session.json: frames[1].left: 'left/r0000_a00.png/b.png' is inside "
        "'left/r0000_a00.png', which is a file too",
    )


def zipfile_entries(data: bytes) -> list[tuple[zipfile.ZipInfo | str, bytes]]:
    zf = zipfile.ZipFile(io.BytesIO(data))
    return [(n, zf.read(n)) for n in zf.namelist()]


def test_a_session_upload_is_decoded_while_no_write_lock_is_held(
    api: Api, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sqlite3
    import threading

    import backend.uploads

    cid = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c"))).json()["id"]
    path = api.platform.database.engine.url.database or ""
    locks: list[str] = []  # could another writer take the lock while each pair was decoded?
    real = backend.uploads.image_size
    one_probe = threading.Lock()  # images are decoded in threads: one probe at a time

    def probing(*args: Any) -> Any:
        with one_probe:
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

    monkeypatch.setattr(backend.uploads, "image_size", probing)
    folder = write_campaign_folder(tmp_path / "s", sessions={"m1": labelled("m1")}) / "sessions" / "m1"
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder))
    assert r.status_code == 202, r.text
    # Six pairs, twelve images, each decoded once, before the write transaction began.
    assert locks == ["free"] * 12
