"""`flapscope process`: a whole campaign folder through the pipeline, with its exports.

Frames are measured by a process pool (every core by default); each worker opens the
campaign once and reads its own frames, so memory stays at a few frames per process.
Results are written as formats.md's Exports say, plus the tables README.md documents.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flapscope.formats import Calibration, CalibrationImages, Campaign, FormatError, read_campaign, write_json
from flapscope.formats.bundle import Bundle, open_bundle
from flapscope.formats.exports import FLAP_COLUMNS, write_csv, write_flap_csv
from flapscope.formats.images import ImageError, read_image
from flapscope.formats.io import CampaignBundle, SessionEntry
from flapscope.pipeline import (
    FrameError,
    FramePoints,
    Measurer,
    ProcessingError,
    ReferenceResult,
    ScenePrior,
    SessionResult,
    cyclic_results,
    measure_scene,
    probe_frames,
    reference_result,
    session_result,
    solve_calibration,
)

POINT_COLUMNS = (
    "revolution",
    "azimuth_index",
    "marker_id",
    "x_mm",
    "y_mm",
    "z_mm",
    "x_rig_mm",
    "y_rig_mm",
    "z_rig_mm",
    "sigma_z_mm",
    "sigma_z_calib_mm",
    "residual_px",
)
LEADLAG_COLUMNS = ("azimuth_index", "azimuth_deg", "lag_deg", "lag_std_deg", "n_used", "n_rejected")
CYCLIC_COLUMNS = (
    "label",
    "base_label",
    "cyclic_deg",
    "r_over_R",
    "azimuth_index",
    "azimuth_deg",
    "delta_mm",
    "fit_mm",
    "amplitude_mm",
    "phase_deg",
    "offset_mm",
    "rms_mm",
)


@dataclass(frozen=True)
class SkippedFrame:
    frame: str
    reason: str

    def to_dict(self) -> dict[str, str]:
        return {"frame": self.frame, "reason": self.reason}


# ---- the process pool ---------------------------------------------------------------------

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


def _measure_task(task: tuple[str, int, int, str, str]) -> FramePoints | SkippedFrame:
    folder, revolution, azimuth, left, right = task
    bundle = _session_bundle(folder)
    measurer: Measurer = _WORKER["measurer"]
    name = f"{folder}/{left}"
    try:
        li = read_image(bundle, left)
        ri = read_image(bundle, right)
        return measurer.measure(li, ri, revolution=revolution, azimuth_index=azimuth, name=name)
    except ImageError as exc:
        return SkippedFrame(name, f"unreadable: {exc}")
    except FrameError as exc:
        return SkippedFrame(name, f"{exc.reason}: {exc}")
    except Exception as exc:  # a frame must never stop the session: report it and go on
        return SkippedFrame(name, f"failed: {type(exc).__name__}: {exc}")


def _tasks(entry: SessionEntry) -> list[tuple[str, int, int, str, str]]:
    return [(entry.folder, f.revolution, f.azimuth_index, f.left, f.right) for f in entry.session.frames]


def measure_session(
    entry: SessionEntry, pool: ProcessPoolExecutor | None, *, progress: bool
) -> tuple[list[FramePoints], list[SkippedFrame]]:
    """Stage 1 over every frame of a session: its frames' points and the frames skipped."""
    tasks = _tasks(entry)
    results: Iterator[FramePoints | SkippedFrame]
    results = map(_measure_task, tasks) if pool is None else pool.map(_measure_task, tasks, chunksize=8)
    bar = tqdm(
        results,
        total=len(tasks),
        desc=entry.session.label,
        unit="pair",
        disable=not progress,
        file=sys.stderr,
    )
    frames: list[FramePoints] = []
    skipped: list[SkippedFrame] = []
    for r in bar:
        (frames if isinstance(r, FramePoints) else skipped).append(r)  # type: ignore[arg-type]
    return frames, skipped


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
    for name in ("flap.csv", "points.csv", "modes.csv", "laws.json", "leadlag.csv"):
        (out / name).unlink(missing_ok=True)


def _write_session(out: Path, result: SessionResult | ReferenceResult) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_flap_csv(out / "flap.csv", result.flap_rows())
    write_csv(out / "points.csv", POINT_COLUMNS, result.points_rows())
    if isinstance(result, SessionResult):
        write_modes_csv(out / "modes.csv", result)
        write_json(out / "laws.json", {"laws": result.laws_rows()})
        write_csv(out / "leadlag.csv", LEADLAG_COLUMNS, result.leadlag_rows())


def write_modes_csv(path: Path, result: SessionResult) -> None:
    order = max((f.order for f in result.modes.fits), default=4)
    cols = [
        "azimuth_index",
        "azimuth_deg",
        "order",
        *[f"a{k}_mm" for k in range(order + 1)],
        *[f"a{k}_std_mm" for k in range(order + 1)],
        "hinge_r_over_R",
        "rms_mm",
        "n_markers",
        "cond",
    ]
    rows: list[dict[str, Any]] = []
    for f in result.modes.fits:
        d = f.to_dict()
        row: dict[str, Any] = {
            "azimuth_index": d["azimuth_index"],
            "azimuth_deg": d["azimuth_deg"],
            "order": f.order,
            "hinge_r_over_R": f.hinge_r_over_R,
            "rms_mm": f.rms_mm,
            "n_markers": int(f.r_over_R.size),
            "cond": f.cond,
        }
        std = f.coef_boot_std if f.coef_boot_std is not None else None
        for k in range(f.order + 1):
            row[f"a{k}_mm"] = float(f.coefficients[k])
            row[f"a{k}_std_mm"] = None if std is None else float(std[k])
        rows.append(row)
    write_csv(path, cols, rows)


def cyclic_rows(cyclic: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for c in cyclic:
        fit = c.get("fit") or {}
        for d in c.get("deltas", []):
            rows.append(
                {
                    "label": c["label"],
                    "base_label": c["base_label"],
                    "cyclic_deg": c["cyclic_deg"],
                    "r_over_R": c.get("r_over_R"),
                    "azimuth_index": d["azimuth_index"],
                    "azimuth_deg": d["azimuth_deg"],
                    "delta_mm": d["delta_mm"],
                    "fit_mm": d.get("fit_mm"),
                    "amplitude_mm": fit.get("amplitude_mm"),
                    "phase_deg": fit.get("phase_deg"),
                    "offset_mm": fit.get("offset_mm"),
                    "rms_mm": fit.get("rms_mm"),
                }
            )
    return rows


def process_campaign(
    campaign_dir: Path,
    out_dir: Path,
    *,
    workers: int | None = None,
    progress: bool = True,
    mode_order: int = 4,
) -> dict[str, Any]:
    """Process every session of a campaign folder into ``out_dir``; the summary.json content.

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
    sessions_out: list[dict[str, Any]] = []
    measured: list[tuple[Any, SessionResult]] = []
    try:
        for entry in cb.sessions:
            _clear_session(out_dir / entry.session.label)
        frames, skipped = measure_session(ref_entry, pool, progress=progress)
        reference = reference_result(campaign, ref_entry.session, frames, rig=rig)
        _write_session(out_dir / ref_entry.session.label, reference)
        write_json(out_dir / "hub_frame.json", reference.hub.to_dict())
        sessions_out.append(_session_summary(ref_entry, reference.summary(), frames, skipped))
        for entry in cb.sessions:
            if entry is ref_entry:
                continue
            frames, skipped = measure_session(entry, pool, progress=progress)
            try:
                result = session_result(campaign, entry.session, frames, reference, rig=rig, order=mode_order)
            except ProcessingError as exc:
                sessions_out.append(
                    {
                        **_session_summary(entry, {"label": entry.session.label}, frames, skipped),
                        "error": str(exc),
                    }
                )
                continue
            _write_session(out_dir / entry.session.label, result)
            measured.append((entry.session, result))
            sessions_out.append(_session_summary(entry, result.summary(), frames, skipped))
    finally:
        if pool is not None:
            pool.shutdown()
    cyclic = cyclic_results(campaign, measured)
    write_csv(out_dir / "cyclic.csv", CYCLIC_COLUMNS, cyclic_rows(cyclic))
    write_json(out_dir / "cyclic.json", {"cyclic": cyclic})
    summary: dict[str, Any] = {
        "campaign": campaign.name,
        "out": str(out_dir),
        "calibration": {"solved_from_images": cal_report is not None, "report": cal_report},
        "scene": scene.to_dict(),
        "sessions": sessions_out,
        "cyclic": [{k: v for k, v in c.items() if k != "deltas"} for c in cyclic],
        "workers": n_workers,
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    write_json(out_dir / "summary.json", summary)
    return summary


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


def _session_summary(
    entry: SessionEntry, result: dict[str, Any], frames: list[FramePoints], skipped: list[SkippedFrame]
) -> dict[str, Any]:
    s = entry.session
    return {
        **result,
        "label": s.label,
        "role": s.role,
        "rotor_speed_rpm": s.rotor_speed_rpm,
        "collective_deg": s.collective_deg,
        "collective_approach": s.collective_approach,
        "cyclic_deg": s.cyclic_deg,
        "frames_total": len(s.frames),
        "frames_used": len(frames),
        "frames_skipped": [k.to_dict() for k in skipped],
    }


__all__ = ["FLAP_COLUMNS", "FormatError", "campaign_scene", "process_campaign"]
