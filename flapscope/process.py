"""`flapscope process`: a whole campaign folder through the pipeline, with its exports.

Frames are measured by a process pool (every core by default), started once for the
campaign: each worker opens the campaign once, reads its own frames (a folder's mapped, the
next ones read while one is measured), decodes and measures them, so memory stays at a few
frames per process. The pool measures the next sessions' frames while this process fits
each session (stage 2), so it never waits for a fit.
Results are written as formats.md's Exports say, plus the tables docs/results.md documents:
every CSV from its result's table (``rows()`` under its columns) through one writer,
:func:`flapscope.formats.exports.csv_text`.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flapscope.formats import Calibration, CalibrationImages, Campaign, FormatError, read_campaign, write_json
from flapscope.formats.bundle import Bundle, open_bundle
from flapscope.formats.exports import FLAP_COLUMNS, write_table
from flapscope.formats.images import (
    Buffer,
    ImageError,
    decode_image,
    image_name,
    read_image,
    read_image_bytes,
)
from flapscope.formats.io import CampaignBundle, SessionEntry
from flapscope.pipeline import (
    FrameError,
    FramePoints,
    Measurer,
    ProcessingError,
    ReferenceResult,
    RunSummary,
    ScenePrior,
    SessionResult,
    SessionSummary,
    SkippedFrame,
    cyclic_deltas,
    measure_scene,
    probe_frames,
    reference_result,
    session_result,
    session_summary,
    solve_calibration,
    tip_path_planes,
)
from flapscope.pipeline.kinds import TABLE_KINDS
from flapscope.pipeline.prefetch import prefetched

#: What `flapscope process` writes in each session's folder (measurement sessions all of them).
SESSION_FILES: tuple[str, ...] = (
    *(k.file.split("/", 1)[1] for k in TABLE_KINDS if k.file is not None and k.file.startswith("<label>/")),
    "laws.json",
    "torsion.json",
    "rotor.json",
)


# ---- the process pool ---------------------------------------------------------------------

#: Frames one pool task measures: its messages' cost is spread over them.
CHUNK_FRAMES = 16
#: Frames the pool measures ahead of the session being collected (and then fitted): it stays
#: busy while the parent fits a session, and at most this many frames' results wait in memory.
LOOKAHEAD_FRAMES = 4096

Task = tuple[str, int, int, str, str]  # session folder, revolution, azimuth index, left, right
Result = FramePoints | SkippedFrame

_WORKER: dict[str, Any] = {}


def _init_worker(
    source: str, calibration: dict[str, Any], campaign: dict[str, Any], scene: dict[str, Any]
) -> None:
    import cv2

    from flapscope.formats import parse_calibration, parse_campaign

    cv2.setNumThreads(1)  # one core a process: the pool is the parallelism
    # A new campaign's bundle: its session folders (often named as another campaign's) anew.
    _WORKER.pop("subs", None)
    _WORKER["bundle"] = open_bundle(source)
    _WORKER["measurer"] = Measurer(
        parse_campaign(campaign, "campaign.json"),
        parse_calibration(calibration, "calibration.json"),
        ScenePrior.from_dict(scene),
    )


def _session_bundle(folder: str) -> Bundle:
    subs: dict[str, Bundle] = _WORKER.setdefault("subs", {})
    if folder not in subs:
        subs[folder] = _WORKER["bundle"].sub(folder)
    return subs[folder]


def _load(task: Task) -> tuple[Buffer, Buffer]:
    """A frame's two encoded images (a folder's mapped, and read ahead by the kernel)."""
    folder, _, _, left, right = task
    bundle = _session_bundle(folder)
    return read_image_bytes(bundle, left), read_image_bytes(bundle, right)


def _measure_loaded(task: Task, loaded: tuple[Buffer, Buffer] | Exception) -> Result:
    folder, revolution, azimuth, left, right = task
    bundle = _session_bundle(folder)
    measurer: Measurer = _WORKER["measurer"]
    name = f"{folder}/{left}"
    try:
        if isinstance(loaded, Exception):
            raise loaded
        li = decode_image(loaded[0], image_name(bundle, left))
        ri = decode_image(loaded[1], image_name(bundle, right))
        return measurer.measure(li, ri, revolution=revolution, azimuth_index=azimuth, name=name)
    except ImageError as exc:
        return SkippedFrame(name, f"unreadable: {exc}")
    except FrameError as exc:
        return SkippedFrame(name, f"{exc.reason}: {exc}")
    except Exception as exc:  # a frame must never stop the session: report it and go on
        return SkippedFrame(name, f"failed: {type(exc).__name__}: {exc}")


def _measure_chunk(tasks: list[Task]) -> list[Result]:
    """Stage 1 of a few frames in this process, the next frames read while one is measured."""
    return [_measure_loaded(task, loaded) for task, loaded in prefetched(tasks, _load)]


def _tasks(entry: SessionEntry) -> list[Task]:
    return [(entry.folder, f.revolution, f.azimuth_index, f.left, f.right) for f in entry.session.frames]


def _chunks(tasks: list[Task]) -> list[list[Task]]:
    return [tasks[i : i + CHUNK_FRAMES] for i in range(0, len(tasks), CHUNK_FRAMES)]


class _Frames:
    """Every session's frames, measured in the order they will be collected: by the pool
    (kept :data:`LOOKAHEAD_FRAMES` ahead of the collecting, so that it never waits for a
    fit), or here in this process when there is no pool."""

    def __init__(self, entries: list[SessionEntry], pool: ProcessPoolExecutor | None, bar: Any) -> None:
        self.pool = pool
        self.bar = bar
        self.todo: deque[tuple[int, list[Task]]] = deque(
            (i, chunk) for i, e in enumerate(entries) for chunk in _chunks(_tasks(e))
        )
        self.running: deque[tuple[int, int, Future[list[Result]]]] = deque()
        self.ahead = 0  # frames submitted to the pool and not collected yet

    def _top_up(self) -> None:
        assert self.pool is not None
        while self.todo and self.ahead < LOOKAHEAD_FRAMES:
            i, chunk = self.todo.popleft()
            self.running.append((i, len(chunk), self.pool.submit(_measure_chunk, chunk)))
            self.ahead += len(chunk)

    def _next_chunk(self, i: int) -> list[Result] | None:
        if self.pool is None:
            if not self.todo or self.todo[0][0] != i:
                return None
            return _measure_chunk(self.todo.popleft()[1])
        self._top_up()
        if not self.running or self.running[0][0] != i:
            return None
        _, n, fut = self.running.popleft()
        self.ahead -= n
        out = fut.result()
        self._top_up()
        return out

    def collect(self, i: int, label: str) -> tuple[list[FramePoints], list[SkippedFrame]]:
        """The ``i``-th session's measured frames and the frames skipped (sessions in order)."""
        frames: list[FramePoints] = []
        skipped: list[SkippedFrame] = []
        self.bar.set_postfix_str(label, refresh=False)
        while (chunk := self._next_chunk(i)) is not None:
            for r in chunk:
                (frames if isinstance(r, FramePoints) else skipped).append(r)  # type: ignore[arg-type]
            self.bar.update(len(chunk))
        return frames, skipped


def measure_session(
    entry: SessionEntry, pool: ProcessPoolExecutor | None, *, progress: bool
) -> tuple[list[FramePoints], list[SkippedFrame]]:
    """Stage 1 over every frame of one session: its frames' points and the frames skipped."""
    with _bar(len(entry.session.frames), entry.session.label, progress) as bar:
        return _Frames([entry], pool, bar).collect(0, entry.session.label)


def _bar(total: int, desc: str, progress: bool) -> Any:
    return tqdm(total=total, desc=desc, unit="pair", disable=not progress, file=sys.stderr)


# ---- the campaign ----------------------------------------------------------------------------


def _calibration(cb: Any, out_dir: Path) -> tuple[Calibration, dict[str, Any] | None]:
    if isinstance(cb.calibration, CalibrationImages):
        calibration, report = solve_calibration(cb.calibration, cb.calibration_bundle)
        write_json(out_dir / "calibration.json", calibration.to_dict())
        write_json(out_dir / "calibration-report.json", report)
        return calibration, report
    return cb.calibration, None


def _clear_session(out: Path) -> None:
    """Remove a session's exports of an earlier run, so that none survives a failure now."""
    for name in SESSION_FILES:
        (out / name).unlink(missing_ok=True)


def _write_session(out: Path, result: SessionResult | ReferenceResult) -> None:
    """Every table of the session as ``<kind>.csv`` (and laws.json for a measurement session)."""
    out.mkdir(parents=True, exist_ok=True)
    for kind, table in result.tables().items():
        write_table(out / f"{kind}.csv", table)
    if isinstance(result, SessionResult):
        write_json(out / "laws.json", result.laws.to_dict())
        if result.torsion is not None:
            write_json(out / "torsion.json", result.torsion.to_dict())
        if result.rotor is not None:
            write_json(out / "rotor.json", result.rotor.to_dict())


def process_campaign(
    campaign_dir: Path,
    out_dir: Path,
    *,
    workers: int | None = None,
    progress: bool = True,
    mode_order: int = 4,
    station_r_over_R: float | None = None,
    reference_blade: int | None = None,
) -> dict[str, Any]:
    """Process every session of a campaign folder into ``out_dir``; the summary.json content.

    ``station_r_over_R``, ``reference_blade``: where and against which blade the blades are
    compared (None: campaign.json ``track``'s, or 0.95 R against the blades' mean).

    Raises FormatError (the folder does not follow the spec), ProcessingError (no reference
    session, or one that cannot give a hub frame) or CalibrationError.
    """
    t0 = time.perf_counter()
    if mode_order < 1:
        raise ProcessingError(f"the mode order must be at least 1, not {mode_order}")
    if workers is not None and workers < 1:
        raise ProcessingError(f"workers must be at least 1, not {workers}")
    if not Path(campaign_dir).exists():
        raise FileNotFoundError(f"{campaign_dir}: no such folder or archive")
    # Frames' images are checked as they are read: a missing or broken one is a skipped
    # frame (formats.md), not a reason to refuse the whole campaign.
    cb = read_campaign(campaign_dir, check_files=False)
    campaign: Campaign = cb.campaign
    ref_entry = cb.reference
    if ref_entry is None:
        raise ProcessingError(
            "the campaign has no reference session (role 'reference', the slow flat run): "
            "the hub frame and the zero of flap come from it"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    calibration, cal_report = _calibration(cb, out_dir)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    scene = campaign_scene(cb, calibration)
    write_json(out_dir / "scene.json", scene.to_dict())
    pool = (
        ProcessPoolExecutor(
            max_workers=n_workers,
            # Not fork: the parent's OpenCV and BLAS thread pools would deadlock the children.
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(str(campaign_dir), calibration.to_dict(), campaign.to_dict(), scene.to_dict()),
        )
        if n_workers > 1
        else None
    )
    if pool is None:
        _init_worker(str(campaign_dir), calibration.to_dict(), campaign.to_dict(), scene.to_dict())
    rig = Measurer(campaign, calibration, scene).rig
    sessions_out: list[SessionSummary] = []
    measured: list[tuple[Any, SessionResult]] = []
    # The reference first (every measurement session is fitted against it), then the others;
    # the pool measures on while each is fitted here.
    order = [ref_entry, *(e for e in cb.sessions if e is not ref_entry)]
    total = sum(len(e.session.frames) for e in order)
    try:
        with _bar(total, campaign.name, progress) as bar:
            source = _Frames(order, pool, bar)
            for entry in cb.sessions:
                _clear_session(out_dir / entry.session.label)
            frames, skipped = source.collect(0, ref_entry.session.label)
            reference = reference_result(campaign, ref_entry.session, frames, rig=rig)
            _write_session(out_dir / ref_entry.session.label, reference)
            write_json(out_dir / "hub_frame.json", reference.hub.to_dict())
            write_table(out_dir / "hub_residuals.csv", reference.hub)
            sessions_out.append(
                session_summary(ref_entry.session, reference, frames_used=len(frames), skipped=skipped)
            )
            for i, entry in enumerate(order[1:], start=1):
                frames, skipped = source.collect(i, entry.session.label)
                try:
                    result = session_result(
                        campaign,
                        entry.session,
                        frames,
                        reference,
                        rig=rig,
                        order=mode_order,
                        station_r_over_R=station_r_over_R,
                        reference_blade=reference_blade,
                    )
                except ProcessingError as exc:
                    sessions_out.append(
                        session_summary(
                            entry.session, None, frames_used=len(frames), skipped=skipped, error=str(exc)
                        )
                    )
                    continue
                _write_session(out_dir / entry.session.label, result)
                measured.append((entry.session, result))
                sessions_out.append(
                    session_summary(entry.session, result, frames_used=len(frames), skipped=skipped)
                )
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    cyclic = cyclic_deltas(campaign, measured)
    for table in (cyclic, cyclic.fits(), cyclic.marker_fits(), cyclic.marker_deltas()):
        write_table(out_dir / f"{table.KIND}.csv", table)
    write_json(out_dir / "cyclic.json", cyclic.to_dict())
    tpp = tip_path_planes(measured)
    write_table(out_dir / "tpp.csv", tpp)
    write_json(out_dir / "tpp.json", tpp.to_dict())
    summary = RunSummary(
        campaign=campaign.name,
        out=str(out_dir),
        solved_from_images=cal_report is not None,
        calibration_report=cal_report,
        scene=scene.to_dict(),
        sessions=tuple(sessions_out),
        cyclic=cyclic,
        workers=n_workers,
        wall_s=round(time.perf_counter() - t0, 3),
    )
    write_table(out_dir / "sessions.csv", summary)
    write_json(out_dir / "summary.json", summary.to_dict())
    return summary.to_dict()


def campaign_scene(cb: CampaignBundle, calibration: Calibration) -> ScenePrior:
    """The scene prior from a few reference frames (or, if none of them reads, the next session's)."""
    campaign = cb.campaign
    tried: list[str] = []
    first = [e for e in cb.sessions if e is cb.reference]
    for entry in [*first, *[e for e in cb.sessions if e is not cb.reference]]:
        bundle = entry.bundle
        pairs = []
        for f in probe_frames(entry.session.frames, campaign.azimuths_per_rev):
            try:
                pairs.append((read_image(bundle, f.left), read_image(bundle, f.right)))
            except ImageError as exc:
                tried.append(str(exc))
        if pairs:
            where = f"{len(pairs)} frames of session {entry.session.label!r}"
            return measure_scene(campaign, calibration, pairs, where=where)
    raise ProcessingError(
        "no session has a readable frame to measure the scene from"
        + (f": {'; '.join(tried[:3])}" if tried else "")
    )


__all__ = [
    "FLAP_COLUMNS",
    "SESSION_FILES",
    "FormatError",
    "SkippedFrame",
    "campaign_scene",
    "process_campaign",
]
