"""`flapscope process` keeps its pool busy: frames are read ahead while one is measured, the
pool measures the next sessions' frames while a session is fitted (at most the lookahead's
worth of results waiting), and the results are those of measuring each frame in turn.
Uncompressed TIFF frames, read as views of their files, give the very exports of the same
pixels as PNG."""

from __future__ import annotations

import json
import multiprocessing
import shutil
import threading
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pytest

from flapscope import process as fp
from flapscope.formats import parse_calibration, read_campaign
from flapscope.formats.bundle import FolderBundle
from flapscope.formats.images import decode_image, read_image_bytes
from flapscope.pipeline.prefetch import prefetched
from flapscope.process import process_campaign

# ---- reading ahead --------------------------------------------------------------------------


def test_prefetched_gives_every_item_in_order_with_its_error() -> None:
    def load(i: int) -> int:
        if i % 3 == 2:
            raise ValueError(f"item {i} is bad")
        return i * 10

    got = list(prefetched(range(10), load, depth=3))
    assert [i for i, _ in got] == list(range(10))
    for i, r in got:
        if i % 3 == 2:
            assert isinstance(r, ValueError) and str(r) == f"item {i} is bad"
        else:
            assert r == i * 10
    assert list(prefetched(range(4), load, depth=0))[1] == (1, 10)


def test_prefetched_reads_depth_items_ahead_and_no_more() -> None:
    started: list[int] = []
    gate = threading.Event()
    lock = threading.Lock()

    def load(i: int) -> int:
        with lock:
            started.append(i)
        if i >= 1:
            gate.wait(10)  # reads of items after the first wait until the test lets them go
        return i

    it = prefetched(range(100), load, depth=2)
    first = next(it)
    assert first == (0, 0)
    # While item 0 is in the consumer's hands, items 1 and 2 are being read, 3 not yet.
    for _ in range(200):
        with lock:
            if sorted(started) == [0, 1, 2]:
                break
        threading.Event().wait(0.01)
    with lock:
        assert sorted(started) == [0, 1, 2]
    gate.set()
    assert [i for i, _ in it] == list(range(1, 100))
    assert sorted(started) == list(range(100))


# ---- the pool fed ahead of the fits ---------------------------------------------------------


def _measurer_args(campaign: Path) -> tuple[str, dict, dict, dict]:  # type: ignore[type-arg]
    cb = read_campaign(campaign, check_files=False)
    calibration = parse_calibration(json.loads((campaign / "calibration.json").read_text()), "c")
    scene = fp.campaign_scene(cb, calibration)
    return str(campaign), calibration.to_dict(), cb.campaign.to_dict(), scene.to_dict()


def test_the_pool_measures_the_next_sessions_while_one_is_collected(
    small_campaign: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fp, "CHUNK_FRAMES", 4)
    monkeypatch.setattr(fp, "LOOKAHEAD_FRAMES", 24)
    cb = read_campaign(small_campaign, check_files=False)
    ref = cb.reference
    assert ref is not None
    # The reference, a measurement session and the one with a bad and a missing image.
    order = [ref, cb.session("750rpm-col4-down"), cb.session("750rpm-col8")]
    args = _measurer_args(small_campaign)
    ctx = multiprocessing.get_context("spawn")
    with (
        ProcessPoolExecutor(2, mp_context=ctx, initializer=fp._init_worker, initargs=args) as pool,
        fp._bar(0, "test", False) as bar,
    ):
        source = fp._Frames(order, pool, bar)
        collected = [source.collect(0, ref.session.label)]
        # Collected the reference (about to be fitted): the next session's frames are already
        # in the pool, up to the lookahead and no further.
        assert source.running and source.running[0][0] == 1
        assert fp.LOOKAHEAD_FRAMES <= source.ahead < fp.LOOKAHEAD_FRAMES + fp.CHUNK_FRAMES
        for i in range(1, len(order)):
            collected.append(source.collect(i, order[i].session.label))
        assert not source.running and not source.todo and source.ahead == 0
    fp._init_worker(*args)  # the same frames measured here, one after the other
    for entry, (frames, skipped) in zip(order, collected, strict=True):
        here, here_skipped = fp.measure_session(entry, None, progress=False)
        assert [f.to_dict() for f in frames] == [f.to_dict() for f in here], entry.session.label
        assert skipped == here_skipped
        assert len(frames) + len(skipped) == len(entry.session.frames)
    # 750rpm-col8 has a cut-short image and a missing one: both reported, in frame order.
    col8 = dict(zip([e.session.label for e in order], collected, strict=True))["750rpm-col8"][1]
    assert [s.reason.split(":")[0] for s in col8] == ["unreadable", "unreadable"]


# ---- uncompressed TIFF through the whole pipeline -------------------------------------------


def _two_sessions(src: Path, dst: Path, *, tiff: bool) -> Path:
    """The reference and one measurement session of ``src`` (PNG), copied, or as TIFF."""
    dst.mkdir(parents=True, exist_ok=True)
    spec = json.loads((src / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    (dst / "campaign.json").write_text(json.dumps(spec))
    shutil.copy(src / "calibration.json", dst / "calibration.json")
    for label in ("50rpm-col0", "750rpm-col4-down"):
        sdir = src / "sessions" / label
        session = json.loads((sdir / "session.json").read_text())
        out = dst / "sessions" / label
        for f in session["frames"]:
            for side in ("left", "right"):
                target = out / (f[side].rsplit(".", 1)[0] + ".tif" if tiff else f[side])
                target.parent.mkdir(parents=True, exist_ok=True)
                if tiff:
                    img = cv2.imread(str(sdir / f[side]), cv2.IMREAD_UNCHANGED)
                    assert cv2.imwrite(str(target), img, [cv2.IMWRITE_TIFF_COMPRESSION, 1])
                    f[side] = target.relative_to(out).as_posix()
                else:
                    shutil.copy(sdir / f[side], target)
        (out / "session.json").write_text(json.dumps(session))
    return dst


def test_uncompressed_tiff_frames_give_the_exports_of_the_same_pixels_as_png(
    small_campaign: Path, tmp_path: Path
) -> None:
    png = _two_sessions(small_campaign, tmp_path / "png", tiff=False)
    tif = _two_sessions(small_campaign, tmp_path / "tif", tiff=True)
    # The TIFFs take the direct path: a frame's image is a view of its mapped file.
    bundle = FolderBundle(tif / "sessions/50rpm-col0")
    data = read_image_bytes(bundle, "left/r0000_a00.tif")
    img = decode_image(data, "left/r0000_a00.tif")
    assert not img.flags.writeable and img.base is not None
    png_img = cv2.imread(str(small_campaign / "sessions/50rpm-col0/left/r0000_a00.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(img, png_img)
    (tmp_path / "empty.tif").write_bytes(b"")
    assert FolderBundle(tmp_path).read_mapped("empty.tif") == b""
    a = process_campaign(png, tmp_path / "out-png", workers=1, progress=False)
    b = process_campaign(tif, tmp_path / "out-tif", workers=1, progress=False)
    assert [s["frames_used"] for s in a["sessions"]] == [s["frames_used"] for s in b["sessions"]]
    counts = [
        len(json.loads((tif / "sessions" / s["label"] / "session.json").read_text())["frames"])
        for s in b["sessions"]
    ]
    assert [s["frames_used"] for s in b["sessions"]] == counts and min(counts) >= 30
    assert not any(s["frames_skipped"] for s in b["sessions"])
    compared = 0
    for path in sorted((tmp_path / "out-png").rglob("*.csv")):
        rel = path.relative_to(tmp_path / "out-png")
        assert (tmp_path / "out-tif" / rel).read_bytes() == path.read_bytes(), rel
        compared += 1
    assert compared >= 12
