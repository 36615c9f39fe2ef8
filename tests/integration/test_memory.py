"""The API's memory is bounded by its settings, not by what it is sent: the probes of issue 11
(item 4), scaled to stay fast, against a real `flapscope serve` whose resident memory is read
from /proc (its peak reset before each probe through /proc/PID/clear_refs). Each probe is
refused, or taken, as it should be, and the API's peak stays under 500 MB (the issue's bound);
an upload of a few hundred MB adds less than 100 MB to it (the body goes to disk, never to
memory). Run with -s for the figures: resident memory before, peak during, per probe.

The 10 GB upload is bench/upload.py's.
"""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from support.formats import CALIBRATION, labelled, png_bytes, write_campaign_folder
from support.platform import zip_folder
from support.probes import blank_png, peak_rss_bytes, rss_bytes
from support.stack import Stack, platform_env

pytestmark = pytest.mark.integration

MB = 1e6
BOUND = 500 * MB  # issue 11: the API's peak for any of the probes


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """The API alone (no worker: nothing needs processing) on the embedded default."""
    home = tmp_path_factory.mktemp("memory")
    stack = Stack(home, platform_env(home))
    try:
        yield stack.start(worker=False, api_log_level="info")
    finally:
        stack.stop()


def measure(stack: Stack, name: str, probe: Any) -> tuple[Any, float]:
    """Run ``probe()``; print the API's resident memory before and its peak during; the peak."""
    pid = stack.procs["api"].pid
    Path(f"/proc/{pid}/clear_refs").write_text("5")  # the peak (VmHWM) starts again from now
    before = rss_bytes(pid)
    result = probe()
    peak = peak_rss_bytes(pid)
    print(f"\n[memory] {name}: RSS before {before / MB:.0f} MB, peak {peak / MB:.0f} MB")
    return result, peak


def zip_entries(entries: dict[str, bytes], *, method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    return buf.getvalue()


def campaign(stack: Stack, tmp: Path, image_size: tuple[int, int] | None = None) -> str:
    root = write_campaign_folder(tmp)
    if image_size is not None:
        cal = {**CALIBRATION, "image_size": list(image_size)}
        (root / "calibration.json").write_text(json.dumps(cal))
    with stack.client() as c:
        r = c.post(
            "/api/v1/campaigns",
            content=zip_folder(root),
            headers={"Content-Type": "application/zip", **stack.auth},
        )
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def session_json(frames: list[dict[str, Any]], label: str) -> bytes:
    return json.dumps({**labelled(label), "frames": frames}, separators=(",", ":")).encode()


def post_session(stack: Stack, cid: str, data: bytes) -> httpx.Response:
    with stack.client() as c:
        return c.post(
            f"/api/v1/campaigns/{cid}/sessions",
            content=data,
            headers={"Content-Type": "application/zip", **stack.auth},
        )


@pytest.fixture(scope="module")
def huge16() -> bytes:
    return blank_png(20_000, 20_000, bit_depth=16)


def test_a_zip_of_images_whose_header_claims_20000_by_20000_is_refused_without_decoding(
    api: Stack, tmp_path: Path, huge16: bytes
) -> None:
    cid = campaign(api, tmp_path / "c")
    huge8 = blank_png(20_000, 20_000, bit_depth=8)
    for name, image in (("16-bit 20000 x 20000 pair", huge16), ("8-bit 20000 x 20000 pair", huge8)):
        sj = session_json([{"revolution": 0, "azimuth_index": 0, "left": "l.png", "right": "r.png"}], "m1")
        data = zip_entries({"session.json": sj, "l.png": image, "r.png": image}, method=zipfile.ZIP_STORED)
        assert len(data) < 2 * MB  # the probe: 1.56 MB
        r, peak = measure(
            api,
            f"session zip of a {name} ({len(data) / MB:.2f} MB)",
            lambda d=data: post_session(api, cid, d),
        )
        assert r.status_code == 422, r.text
        assert "is 20000 x 20000 pixels" in r.json()["detail"]
        assert peak < BOUND


def test_a_streamed_pair_whose_header_claims_20000_by_20000_is_refused_without_decoding(
    api: Stack, tmp_path: Path, huge16: bytes
) -> None:
    cid = campaign(api, tmp_path / "c")
    with api.client() as c:
        sid = c.post(
            f"/api/v1/campaigns/{cid}/streams", json={**labelled("s1"), "frames": []}, headers=api.auth
        ).json()["id"]

        def put() -> httpx.Response:
            files = {"left": ("l.png", huge16, "image/png"), "right": ("r.png", huge16, "image/png")}
            return c.put(f"/api/v1/sessions/{sid}/frames/0/0", files=files, headers=api.auth)

        r, peak = measure(api, "frame PUT of a 16-bit 20000 x 20000 pair", put)
    assert r.status_code == 422 and "is 20000 x 20000 pixels" in r.json()["detail"]
    assert peak < BOUND


def test_a_session_json_of_a_million_frames_is_refused_by_its_size_and_by_its_count(
    api: Stack, tmp_path: Path
) -> None:
    cid = campaign(api, tmp_path / "c")
    for n, status, fragment in (
        (1_000_000, 413, "(FLAPSCOPE_MAX_JSON_BYTES)"),  # 70 MB of JSON: refused by its size
        (200_000, 422, "lists 200000 frames; a session may have at most 100000"),  # 14 MB: by its count
    ):
        frames = [
            {"revolution": i // 18, "azimuth_index": i % 18, "left": "l.png", "right": "r.png"}
            for i in range(n)
        ]
        data = zip_entries({"session.json": session_json(frames, "m1")})
        r, peak = measure(api, f"session.json of {n} frames", lambda d=data: post_session(api, cid, d))
        assert r.status_code == status, r.text[:500]
        assert fragment in r.json()["detail"]
        assert len(r.content) < 2000  # a few lines, not hundreds of MB of problems
        assert peak < BOUND


def test_frames_that_all_name_one_pair_cost_one_pair(api: Stack, tmp_path: Path) -> None:
    cid = campaign(api, tmp_path / "c")
    frames = [
        {"revolution": i // 3, "azimuth_index": i % 3, "left": "l.png", "right": "r.png"}
        for i in range(100_000)
    ]
    data = zip_entries(
        {"session.json": session_json(frames, "m1"), "l.png": png_bytes(), "r.png": png_bytes()}
    )
    r, peak = measure(api, "100000 frames naming one valid pair", lambda: post_session(api, cid, data))
    assert r.status_code == 202, r.text
    with api.client() as c:
        assert c.get(f"/api/v1/sessions/{r.json()['id']}").json()["frames"]["total"] == 100_000
    assert peak < BOUND


def test_an_upload_of_hundreds_of_mb_goes_to_disk_not_to_memory(api: Stack, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    big = tmp_path / "big.zip"
    with zipfile.ZipFile(big, "w", zipfile.ZIP_STORED) as zf:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(root).as_posix())
        with zf.open("notes/recording.bin", "w", force_zip64=True) as fh:  # 300 MB nobody reads
            block = os.urandom(1 << 20)
            for _ in range(300):
                fh.write(block)
    size = big.stat().st_size
    pid = api.procs["api"].pid
    baseline = rss_bytes(pid)

    def raw() -> httpx.Response:
        with api.client() as c, big.open("rb") as fh:
            return c.post(
                "/api/v1/campaigns", content=fh, headers={"Content-Type": "application/zip", **api.auth}
            )

    def multipart() -> httpx.Response:
        with api.client() as c, big.open("rb") as fh:
            return c.post(
                "/api/v1/campaigns", files={"file": ("big.zip", fh, "application/zip")}, headers=api.auth
            )

    for name, send in (("raw", raw), ("multipart", multipart)):
        r, peak = measure(api, f"{size / MB:.0f} MB upload, {name}", send)
        assert r.status_code == 201, r.text
        assert peak < baseline + 100 * MB, (peak, baseline)
    assert list((api.home / "var" / "spool").iterdir()) == []


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_the_check_of_an_upload_is_given_up_when_its_client_leaves(api: Stack, tmp_path: Path) -> None:
    """200 distinct 4096 x 4096 pairs take many seconds to decode: the client leaves after one,
    and the API stops decoding (its CPU time stops growing) and keeps nothing."""
    cid = campaign(api, tmp_path / "c", image_size=(4096, 4096))
    image = blank_png(4096, 4096, bit_depth=16)
    frames = [
        {"revolution": i // 3, "azimuth_index": i % 3, "left": f"l{i}.png", "right": f"r{i}.png"}
        for i in range(200)
    ]
    entries = {"session.json": session_json(frames, "slow")}
    entries.update({f"{side}{i}.png": image for i in range(200) for side in ("l", "r")})
    data = zip_entries(entries)
    log = api.log("api")
    seen = len(log.read_text(errors="replace"))
    with (
        pytest.raises(httpx.ReadTimeout),
        httpx.Client(base_url=api.base_url, timeout=httpx.Timeout(60.0, read=1.5)) as c,
    ):
        c.post(
            f"/api/v1/campaigns/{cid}/sessions",
            content=data,
            headers={"Content-Type": "application/zip", **api.auth},
        )
    deadline = time.monotonic() + 30.0
    while "given up" not in log.read_text(errors="replace")[seen:]:
        assert time.monotonic() < deadline, log.read_text(errors="replace")[seen:]
        time.sleep(0.2)
    pid = api.procs["api"].pid
    first = cpu_seconds(pid)
    time.sleep(2.0)
    assert cpu_seconds(pid) - first < 0.5  # idle: no image is being decoded any more
    with api.client() as c:
        sessions = c.get(f"/api/v1/campaigns/{cid}").json()["sessions"]
    assert sessions == []
