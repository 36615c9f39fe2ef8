"""Rates of one campaign folder, for bench/process.py: decode-only, measure-only (frames in
memory), `flapscope process`, and stage 2 at full size; wall time and CPU time of every
process involved (this one and its children), since the machine may be shared."""

from __future__ import annotations

import dataclasses
import multiprocessing
import resource
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flapscope import process as fp
from flapscope.formats import read_campaign
from flapscope.formats.images import decode_image
from flapscope.formats.io import SessionEntry
from flapscope.pipeline import FramePoints, Measurer, reference_result, session_result


def cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its children that have ended."""
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def peak_mib() -> float:
    return (
        max(
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
            resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
        )
        / 1024.0
    )


def load() -> str:
    with open("/proc/loadavg") as fh:
        return " ".join(fh.read().split()[:3])


@dataclass(frozen=True)
class Run:
    pairs: int
    wall_s: float
    cpu_s: float

    @property
    def rate(self) -> float:
        return self.pairs / self.wall_s

    @property
    def cpu_ms(self) -> float:
        """CPU milliseconds a pair, every process counted."""
        return 1e3 * self.cpu_s / self.pairs


def timed(pairs: int, fn: Callable[[], Any]) -> Run:
    c0, t0 = cpu_s(), time.perf_counter()
    fn()
    return Run(pairs, time.perf_counter() - t0, cpu_s() - c0)


def _decode_chunk(tasks: list[fp.Task]) -> int:
    """Read and decode a chunk's frames as `flapscope process` does, and read every pixel once
    (an uncompressed TIFF's image is a view of its file: its pages are read when touched)."""
    n = 0
    for _task, loaded in fp.prefetched(tasks, fp._load):
        if isinstance(loaded, Exception):
            continue
        for data in loaded:
            n += int(decode_image(data, "bench").max() >= 0)
    return n


def _order(campaign: Path) -> list[SessionEntry]:
    cb = read_campaign(campaign, check_files=False)
    ref = cb.reference
    assert ref is not None
    return [ref, *(e for e in cb.sessions if e is not ref)]


def pairs_of(campaign: Path) -> int:
    return sum(len(e.session.frames) for e in _order(campaign))


def decode_only(campaign: Path, workers: int) -> Run:
    """Every frame read and decoded by ``workers`` processes, nothing measured."""
    chunks = [c for e in _order(campaign) for c in fp._chunks(fp._tasks(e))]
    n = sum(len(c) for c in chunks)
    init = (str(campaign), *_specs(campaign))

    def run() -> None:
        if workers == 1:
            fp._init_worker(*init)
            for c in chunks:
                _decode_chunk(c)
            return
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=fp._init_worker, initargs=init) as pool:
            list(pool.map(_decode_chunk, chunks))

    return timed(n, run)


def _specs(campaign: Path) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    cb = read_campaign(campaign, check_files=False)
    scene = fp.campaign_scene(cb, cb.calibration)  # type: ignore[arg-type]
    return cb.calibration.to_dict(), cb.campaign.to_dict(), scene.to_dict()


def fixed_costs(campaign: Path, workers: int) -> tuple[float, float]:
    """CPU seconds `flapscope process` spends whatever the campaign's size: reading the campaign
    and measuring its scene, and starting its pool of ``workers`` (none for 1)."""
    c0 = cpu_s()
    init = (str(campaign), *_specs(campaign))
    c1 = cpu_s()
    if workers > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=fp._init_worker, initargs=init) as pool:
            list(pool.map(len, [[]] * workers))
    return c1 - c0, cpu_s() - c1


def process(campaign: Path, workers: int) -> tuple[Run, dict[str, Any]]:
    """`flapscope process` on the campaign with ``workers`` processes (1: no pool)."""
    out: dict[str, Any] = {}

    def run() -> None:
        with tempfile.TemporaryDirectory() as tmp:
            out.update(fp.process_campaign(campaign, Path(tmp), workers=workers, progress=False))

    r = timed(pairs_of(campaign), run)
    return r, out


@dataclass(frozen=True)
class Costs:
    """One core's CPU milliseconds a pair, decode and measure (frames in memory), and the CPU
    seconds of stage 2 of a reference and of a measurement session: ``fits[revolutions]``."""

    decode_ms: float
    measure_ms: float
    fits: dict[int, tuple[float, float]]


def _grown(fps: list[FramePoints], entry: SessionEntry, revolutions: int) -> tuple[list[FramePoints], Any]:
    """The session's measured frames repeated to ``revolutions`` revolutions (stage 2's input at
    full size: the sample's revolutions in turn)."""
    n0 = max(f.revolution for f in fps) + 1
    spec = {(f.revolution, f.azimuth_index): f for f in entry.session.frames}
    grown: list[FramePoints] = []
    frames = []
    for r in range(revolutions):
        for p in fps:
            if p.revolution == r % n0:
                grown.append(FramePoints(r, p.azimuth_index, p.measurement))
                frames.append(dataclasses.replace(spec[(p.revolution, p.azimuth_index)], revolution=r))
    return grown, dataclasses.replace(entry.session, frames=tuple(frames))


def costs(campaign: Path, *, revolutions: tuple[int, ...]) -> Costs:
    """Decode and measure costs on the reference and the first measurement session (CPU time of
    this process, best of two passes; the decode's reads are not overlapped here, so they count),
    and their fits at each of ``revolutions`` revolutions."""
    import cv2

    cv2.setNumThreads(1)
    cb = read_campaign(campaign, check_files=False)
    calibration, spec, scene = _specs(campaign)
    fp._init_worker(str(campaign), calibration, spec, scene)
    m: Measurer = fp._WORKER["measurer"]
    ref, first = _order(campaign)[:2]
    decoded: dict[str, list[tuple[Any, Any, Any]]] = {}
    dec = 1e9
    for _ in range(2):
        t0 = time.process_time()
        for e in (ref, first):
            frames = []
            for t, loaded in fp.prefetched(fp._tasks(e), fp._load):
                assert not isinstance(loaded, Exception), loaded
                a, b = (np.array(decode_image(x, "bench")) for x in loaded)  # every pixel read
                frames.append((t, a, b))
            decoded[e.folder] = frames
        dec = min(dec, time.process_time() - t0)
    n = sum(len(v) for v in decoded.values())
    meas = 1e9
    points: dict[str, list[FramePoints]] = {}
    for _ in range(2):
        t0 = time.process_time()
        for folder, frames in decoded.items():
            points[folder] = [m.measure(a, b, revolution=t[1], azimuth_index=t[2]) for t, a, b in frames]
        meas = min(meas, time.process_time() - t0)
    fits = {}
    for revs in revolutions:
        rp, rs = _grown(points[ref.folder], ref, revs)
        sp, ss = _grown(points[first.folder], first, revs)
        t0 = time.process_time()
        rr = reference_result(cb.campaign, rs, rp, rig=m.rig)
        t1 = time.process_time()
        session_result(cb.campaign, ss, sp, rr, rig=m.rig)
        fits[revs] = (t1 - t0, time.process_time() - t1)
    return Costs(1e3 * dec / n, 1e3 * meas / n, fits)
