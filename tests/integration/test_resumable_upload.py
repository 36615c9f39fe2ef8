"""Resumable uploads through real processes: the protocol (parts checked by size and SHA-256,
kept on disk, completed through the ordinary checks, nothing kept on refusal), and
`flapscope upload` cut off mid-upload by a TCP proxy the test kills, then run again: it resumes
where it stopped (the parts the server has are not sent again), the campaign is processed to
the tables of `flapscope process`, and a third run sends nothing."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
from support.flap_tables import assert_same_table, parse_flap_csv
from support.stack import Stack, platform_env
from support.tcp_proxy import TcpProxy

from backend.upload_client import campaign_files, deterministic_zip

pytestmark = pytest.mark.integration

PART = 1024 * 1024


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory, pg_url: str, redis_url: str) -> Iterator[Stack]:
    """API and worker with 1 MiB parts (a tiny session's zip is tens of parts)."""
    home = tmp_path_factory.mktemp("resumable")
    s = Stack(
        home, platform_env(home, database_url=pg_url, broker_url=redis_url, resumable_part_bytes=str(PART))
    )
    try:
        yield s.start()
    finally:
        s.stop()


def _zip(tmp: Path, files: list[tuple[Path, str]], name: str) -> tuple[Path, int, str]:
    z = tmp / name
    size, sha = deterministic_zip(z, files)
    return z, size, sha


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _uploads_left(stack: Stack) -> list[Path]:
    root = stack.home / "var" / "storage" / "uploads"
    return [p for p in root.rglob("*") if p.is_file()] if root.exists() else []


def test_parts_are_checked_kept_on_disk_and_completed_through_the_ordinary_checks(
    stack: Stack, tiny_campaign: Path, tmp_path: Path
) -> None:
    top, sessions = campaign_files(tiny_campaign)
    cz, csize, csha = _zip(tmp_path, top, "campaign.zip")
    label, files = sessions[0]
    sz, ssize, ssha = _zip(tmp_path, files, "session.zip")
    data = sz.read_bytes()
    with stack.client() as c:
        h = stack.auth
        r = c.post("/api/v1/uploads", json={"kind": "campaign", "size": csize, "sha256": csha}, headers=h)
        assert r.status_code == 201, r.text
        up = r.json()
        c.put(
            f"/api/v1/uploads/{up['id']}/parts/1",
            content=cz.read_bytes(),
            headers={**h, "X-Part-SHA256": _sha(cz.read_bytes())},
        ).raise_for_status()
        r = c.post(f"/api/v1/uploads/{up['id']}/complete", headers=h)
        assert r.status_code == 201, r.text
        campaign = r.json()
        assert campaign["sessions"] == []
        # The same archive again: held, nothing to send.
        again = c.post(
            "/api/v1/uploads", json={"kind": "campaign", "size": csize, "sha256": csha}, headers=h
        ).json()
        assert again["id"] is None and again["held"]["id"] == campaign["id"]

        body = {"kind": "session", "campaign_id": campaign["id"], "size": ssize, "sha256": ssha}
        r = c.post("/api/v1/uploads", json=body, headers=h)
        assert r.status_code == 201, r.text
        up = r.json()
        assert up["part_size"] == PART and up["part_count"] == -(-ssize // PART) >= 3 and up["parts"] == []
        uid, n = up["id"], up["part_count"]
        part = lambda k: data[(k - 1) * PART : k * PART]  # noqa: E731
        # Out of order; a part whose bytes do not match its checksum, or of the wrong size, is refused.
        c.put(
            f"/api/v1/uploads/{uid}/parts/2", content=part(2), headers={**h, "X-Part-SHA256": _sha(part(2))}
        ).raise_for_status()
        r = c.put(
            f"/api/v1/uploads/{uid}/parts/1", content=part(1), headers={**h, "X-Part-SHA256": _sha(part(3))}
        )
        assert r.status_code == 422 and "does not match its SHA-256" in r.json()["detail"]
        r = c.put(
            f"/api/v1/uploads/{uid}/parts/1",
            content=part(1)[:-1],
            headers={**h, "X-Part-SHA256": _sha(part(1)[:-1])},
        )
        assert r.status_code == 422 and f"must be {PART} bytes" in r.json()["detail"]
        # Creating it again finds it, with the one good part.
        found = c.post("/api/v1/uploads", json=body, headers=h).json()
        assert found["id"] == uid and [(p["number"], p["sha256"]) for p in found["parts"]] == [
            (2, _sha(part(2)))
        ]
        r = c.post(f"/api/v1/uploads/{uid}/complete", headers=h)
        assert r.status_code == 409 and "parts missing: 1, 3" in r.json()["detail"]
        for k in [1, *range(3, n + 1)]:
            c.put(
                f"/api/v1/uploads/{uid}/parts/{k}",
                content=part(k),
                headers={**h, "X-Part-SHA256": _sha(part(k))},
            ).raise_for_status()
        parts_on_disk = [p for p in _uploads_left(stack) if "/parts/" in p.as_posix()]
        assert len(parts_on_disk) == n and sum(p.stat().st_size for p in parts_on_disk) == ssize
        r = c.post(f"/api/v1/uploads/{uid}/complete", headers=h)
        assert r.status_code == 202, r.text
        created = r.json()
        assert created["label"] == label
        assert _uploads_left(stack) == []
        assert c.get(f"/api/v1/uploads/{uid}", headers=h).status_code == 404
        held = c.post("/api/v1/uploads", json=body, headers=h).json()
        assert held["held"] == {"id": created["id"], "label": label, "job_id": created["job_id"]}

        # A refused archive: the ordinary route's refusal, and nothing kept (no upload, no session).
        bad_files = [(p, n) for p, n in files if n != "session.json"]
        spec = json.loads((tiny_campaign / "sessions" / label / "session.json").read_text())
        spec["label"] = "another"
        spec["frames"][0]["left"] = "left/missing.png"
        (tmp_path / "session.json").write_text(json.dumps(spec))
        bz, bsize, bsha = _zip(tmp_path, [*bad_files, (tmp_path / "session.json", "session.json")], "bad.zip")
        bad = c.post(
            "/api/v1/uploads",
            json={"kind": "session", "campaign_id": campaign["id"], "size": bsize, "sha256": bsha},
            headers=h,
        ).json()
        raw = bz.read_bytes()
        for k in range(1, bad["part_count"] + 1):
            p = raw[(k - 1) * PART : k * PART]
            c.put(
                f"/api/v1/uploads/{bad['id']}/parts/{k}", content=p, headers={**h, "X-Part-SHA256": _sha(p)}
            ).raise_for_status()
        r = c.post(f"/api/v1/uploads/{bad['id']}/complete", headers=h)
        assert r.status_code == 422 and "'left/missing.png' is not in the bundle" in r.json()["detail"]
        assert _uploads_left(stack) == []
        labels = [s["label"] for s in c.get(f"/api/v1/campaigns/{campaign['id']}").json()["sessions"]]
        assert labels == [label]
        assert c.delete(f"/api/v1/campaigns/{campaign['id']}", headers=h).status_code == 204


def _upload_command(url: str, token: str, campaign: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "flapscope.cli",
            "upload",
            str(campaign),
            "--server",
            url,
            "--token",
            token,
            "--json",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_flapscope_upload_cut_off_mid_upload_resumes_and_skips_what_the_server_has(
    stack: Stack, tiny_campaign: Path, processed: Path
) -> None:
    api = urlsplit(stack.base_url)
    proxy = TcpProxy((api.hostname or "127.0.0.1", int(api.port or 80)))
    _top, sessions = campaign_files(tiny_campaign)
    total = sum(p.stat().st_size for _, files in sessions for p, _ in files)
    # The link drops once a third of the sessions' bytes have gone up, in the middle of a session.
    proxy.start(cut_after=total // 3)
    first = _upload_command(proxy.url, stack.token, tiny_campaign, "--retries", "2", "--backoff", "0.2")
    assert proxy.was_cut.is_set()
    assert first.returncode == 1, first.stderr
    assert "run the same command again to resume" in first.stderr
    kept = sum(p.stat().st_size for p in _uploads_left(stack) if "/parts/" in p.as_posix())
    assert kept >= PART  # the parts received before the cut are on the server's disk
    proxy.start()  # the link is back, on the same address
    second = _upload_command(proxy.url, stack.token, tiny_campaign, "--quiet")
    assert second.returncode == 0, second.stderr
    # Resumed: the parts the server had were not sent again.
    assert proxy.sent < total - kept + total // 10, (proxy.sent, total, kept)
    result = json.loads(second.stdout.strip().splitlines()[-1])
    assert sorted(s["label"] for s in result["sessions"]) == sorted(label for label, _ in sessions)
    stack.wait_jobs([s["job_id"] for s in result["sessions"]])
    with stack.client() as c:
        for s in result["sessions"]:
            got = parse_flap_csv(c.get(f"/api/v1/sessions/{s['id']}/flap.csv").text)
            assert_same_table(
                got, parse_flap_csv((processed / s["label"] / "flap.csv").read_text()), s["label"]
            )
    assert _uploads_left(stack) == []
    # Everything is on the server: a third run sends no part and answers the same.
    proxy.start()
    third = _upload_command(proxy.url, stack.token, tiny_campaign, "--quiet")
    assert third.returncode == 0, third.stderr
    again: dict[str, Any] = json.loads(third.stdout.strip().splitlines()[-1])
    assert again["id"] == result["id"] and not any(s["sent"] for s in again["sessions"])
    assert "already on the server" in third.stdout
    assert proxy.sent < 64 * 1024  # a few JSON requests, no part
    proxy.stop()
