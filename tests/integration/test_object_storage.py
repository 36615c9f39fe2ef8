"""Raw images in an object store: FLAPSCOPE_STORAGE_URL=s3://bucket/prefix through fsspec and s3fs,
against a real S3-compatible server process (moto's standalone server). A campaign uploaded over
HTTP (`flapscope upload`: resumable, its parts kept in the bucket) is stored in the bucket and nowhere else, processed by a real Celery worker reading it
back from the bucket, gives the bytes of `flapscope process`; deleting it empties its prefix."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from support.platform_checks import check_every_csv_is_the_bytes_of_flapscope_process
from support.s3 import S3Server
from support.stack import Stack, platform_env

from backend.storage import Storage, StorageError

pytestmark = pytest.mark.integration


def test_storage_keeps_bytes_by_key_in_a_bucket(s3_server: S3Server) -> None:
    bucket = s3_server.new_bucket()
    storage = Storage(f"s3://{bucket}/root", s3_server.options())
    data = bytes(range(256)) * 4096
    sha = storage.put("campaigns/c1/sessions/s1/files/left/r0000_a00.png", data)
    assert sha == hashlib.sha256(data).hexdigest()
    assert storage.get("campaigns/c1/sessions/s1/files/left/r0000_a00.png", sha=sha) == data
    assert bytes(storage.get_buffer("campaigns/c1/sessions/s1/files/left/r0000_a00.png", sha=sha)) == data
    storage.put("campaigns/c1/archive.zip", b"zip")
    storage.put("campaigns/c2/archive.zip", b"other")
    assert list(storage.keys("campaigns/c1")) == [
        "campaigns/c1/archive.zip",
        "campaigns/c1/sessions/s1/files/left/r0000_a00.png",
    ]
    # Another process's view of the same bucket (no listing cached) sees the objects.
    other = Storage(f"s3://{bucket}/root", s3_server.options())
    assert other.exists("campaigns/c2/archive.zip")
    with pytest.raises(StorageError, match="does not match its recorded SHA-256"):
        other.get("campaigns/c2/archive.zip", sha=sha)
    storage.delete_prefix("campaigns/c1")
    assert list(other.keys()) == ["campaigns/c2/archive.zip"]
    with pytest.raises(StorageError, match=r"'campaigns/c1/archive\.zip' is missing from"):
        other.get("campaigns/c1/archive.zip")
    # The objects are in the bucket under the prefix, as any S3 client sees them.
    assert s3_server.filesystem().find(f"{bucket}/root") == [f"{bucket}/root/campaigns/c2/archive.zip"]


def _upload(stack: Stack, campaign: Path) -> dict[str, Any]:
    """`flapscope upload` (resumable, in 1 MiB parts kept in the bucket) of the campaign folder."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flapscope.cli",
            "upload",
            str(campaign),
            "--server",
            stack.base_url,
            "--token",
            stack.token,
            "--json",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    created = dict(json.loads(r.stdout.strip().splitlines()[-1]))
    stack.wait_jobs([s["job_id"] for s in created["sessions"]])
    return created


def test_a_campaign_kept_in_s3_gives_the_bytes_of_flapscope_process(
    s3_server: S3Server,
    fresh_pg_url: str,
    redis_url: str,
    tiny_campaign: Path,
    processed: Path,
    tmp_path: Path,
) -> None:
    bucket = s3_server.new_bucket()
    home = tmp_path / "home"
    settings = {**s3_server.settings(bucket), "resumable_part_bytes": str(1024 * 1024)}
    stack = Stack(home, platform_env(home, database_url=fresh_pg_url, broker_url=redis_url, **settings))
    stack.start()
    try:
        created = _upload(stack, tiny_campaign)
        with stack.client() as c:
            check_every_csv_is_the_bytes_of_flapscope_process(c, created, processed)
            frames = {
                s["id"]: c.get(f"/api/v1/sessions/{s['id']}/frames").json() for s in created["sessions"]
            }
        fs = s3_server.filesystem()
        prefix = f"{bucket}/flapscope/campaigns/{created['id']}"
        objects = fs.find(prefix)
        for s in created["sessions"]:
            images = [o for o in objects if o.startswith(f"{prefix}/sessions/{s['id']}/files/")]
            assert len(images) == 2 * len(frames[s["id"]]), s["label"]
            # What the database recorded is what the bucket holds.
            recorded = {f["left_sha256"] for f in frames[s["id"]]} | {
                f["right_sha256"] for f in frames[s["id"]]
            }
            assert {hashlib.sha256(fs.cat_file(o)).hexdigest() for o in images[:6]} <= recorded
        assert f"{prefix}/archive.zip" in objects
        assert fs.find(f"{bucket}/flapscope/uploads") == []  # the parts were removed once kept
        local = home / "var" / "storage"
        assert not local.exists() or not any(p.is_file() for p in local.rglob("*")), (
            "images kept on local disk"
        )
        with stack.client() as c:
            assert c.delete(f"/api/v1/campaigns/{created['id']}", headers=stack.auth).status_code == 204
        assert fs.find(prefix) == []
    finally:
        stack.stop()


def test_prepare_makes_a_missing_bucket_and_leaves_an_existing_one(s3_server: S3Server) -> None:
    fs = s3_server.filesystem()
    name = f"flapscope-new-{hashlib.sha256(str(id(fs)).encode()).hexdigest()[:8]}"
    assert not fs.exists(name)
    storage = Storage(f"s3://{name}/raw", s3_server.options())
    storage.prepare()
    assert fs.exists(name)
    storage.put("k", b"kept")
    Storage(f"s3://{name}/raw", s3_server.options()).prepare()  # again: nothing made, nothing lost
    assert storage.get("k") == b"kept"
