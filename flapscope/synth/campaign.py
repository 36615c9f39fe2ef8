"""Write a synthetic campaign folder (formats.md, Exports layout) with its ground truth.

This is the rig's edge to the file system: images are rendered by a pool of worker
processes (each frame seeded from (seed, session, revolution, azimuth), so the bytes do
not depend on the number of workers) and written by them; the parent writes the JSON
files and the truth tables in a fixed order. docs/synth-truth.md describes ``truth/``.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2

from flapscope.formats import CalibrationImages, Frame, ImagePair, Session, write_json
from flapscope.formats.images import Image
from flapscope.synth.config import State
from flapscope.synth.rig import STREAM_CAMPAIGN, SyntheticRig, session_key
from flapscope.synth.truth import CalibrationTruth, FrameTruth
from flapscope.synth.truth_files import write_truth

# PNG without filtering and Huffman-only coding: 3x faster than zlib's default on noisy
# images and smaller too (the noise makes filters and matching useless).
_PNG_PARAMS = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_NONE,
]


@dataclass(frozen=True)
class FrameJob:
    """One frame to render: which, and the imperfections the campaign drew for it."""

    state_index: int
    revolution: int
    azimuth_index: int
    glints: tuple[int, int]
    underexposed: tuple[int, ...]

    @property
    def left(self) -> str:
        return f"left/r{self.revolution:04d}_a{self.azimuth_index:02d}.png"

    @property
    def right(self) -> str:
        return f"right/r{self.revolution:04d}_a{self.azimuth_index:02d}.png"


@dataclass(frozen=True)
class CalibrationJob:
    index: int


Job = FrameJob | CalibrationJob


def plan_session(
    rig: SyntheticRig, state_index: int, revolutions: int, *, azimuths: Collection[int] | None = None
) -> tuple[list[FrameJob], list[tuple[int, int]]]:
    """The frames of one session to render and the (revolution, azimuth) pairs dropped.

    ``azimuths``: render only these azimuth indices (None: all); the frames rendered, and what
    is drawn for them, are the same as in the whole session.
    """
    state = rig.states[state_index]
    opts = rig.options
    jobs: list[FrameJob] = []
    dropped: list[tuple[int, int]] = []
    key = session_key(state.label)
    n_az = rig.rotor.azimuths_per_rev
    n = revolutions * n_az
    # A fixed number of drops a session (the rate times the frames, rounded), at random places.
    n_drop = min(round(opts.drop_rate * n), n - 1)
    drops = {int(i) for i in rig.rng(STREAM_CAMPAIGN, key, 0).choice(n, size=n_drop, replace=False)}
    for rev in range(revolutions):
        for az in range(n_az):
            rng = rig.rng(STREAM_CAMPAIGN, key, 1, rev, az)
            drop = rev * n_az + az in drops
            glints = (int(rng.poisson(opts.glints_per_image)), int(rng.poisson(opts.glints_per_image)))
            under = tuple(
                int(i) for i in rig.marker_ids[rng.random(len(rig.marker_ids)) < opts.underexposed_rate]
            )
            if azimuths is not None and az not in azimuths:
                continue
            if drop:
                dropped.append((rev, az))
            else:
                jobs.append(FrameJob(state_index, rev, az, glints, under))
    return jobs, dropped


def encode_png(image: Image) -> bytes:
    """Grayscale PNG bytes (8-bit for uint8, 16-bit for uint16), unfiltered and
    Huffman-coded (fast for noisy images)."""
    ok, buf = cv2.imencode(".png", image, _PNG_PARAMS)
    if not ok:
        raise OSError("an image could not be encoded as PNG")
    return bytes(buf.tobytes())


def _session_dir(out: Path, state: State) -> Path:
    return out / "sessions" / state.label


_WORKER: dict[str, Any] = {}


def _init_worker(rig: SyntheticRig, out: Path) -> None:
    _WORKER["rig"] = rig
    _WORKER["out"] = out


def _run(job: Job) -> tuple[Job, FrameTruth | CalibrationTruth]:
    rig: SyntheticRig = _WORKER["rig"]
    out: Path = _WORKER["out"]
    if isinstance(job, CalibrationJob):
        left, right, ctruth = rig.render_calibration_pair(job.index)
        (out / "calib" / f"left_{job.index:02d}.png").write_bytes(encode_png(left))
        (out / "calib" / f"right_{job.index:02d}.png").write_bytes(encode_png(right))
        return job, ctruth
    state = rig.states[job.state_index]
    frame = rig.render_frame(
        state, job.revolution, job.azimuth_index, glints=job.glints, underexposed=job.underexposed
    )
    base = _session_dir(out, state)
    (base / job.left).write_bytes(encode_png(frame.left))
    (base / job.right).write_bytes(encode_png(frame.right))
    return job, frame.truth


def _results(rig: SyntheticRig, out: Path, jobs: list[Job], workers: int) -> Iterator[tuple[Job, Any]]:
    if workers <= 1:
        _init_worker(rig, out)
        for job in jobs:
            yield _run(job)
        return
    # Fork is fastest (workers inherit the rig) but unsafe once the parent runs threads.
    fork = "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
    ctx = multiprocessing.get_context("fork" if fork else "spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=(rig, out)) as pool:
        yield from pool.imap_unordered(_run, jobs, chunksize=1)


def default_workers() -> int:
    """Every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def write_campaign(
    out: Path,
    *,
    preset: str,
    revolutions: int | None,
    seed: int,
    workers: int | None,
    progress: bool = False,
    rig: SyntheticRig | None = None,
    azimuths: Collection[int] | None = None,
) -> None:
    """Render the ``preset`` campaign (or ``rig``'s, when given) into the folder ``out``.

    ``revolutions`` None takes the preset's; ``workers`` None uses every core; ``progress``
    draws a progress bar on stderr; ``azimuths`` renders only those azimuth indices of each
    session (quick tests). ``out`` must not exist or be empty (FileExistsError).
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out}: exists and is not empty")
    the_rig = rig if rig is not None else SyntheticRig.from_preset(preset, seed=seed)
    revs = the_rig.options.revolutions if revolutions is None else int(revolutions)
    if revs < 1:
        raise ValueError("revolutions must be at least 1")
    n_workers = default_workers() if workers is None else max(1, int(workers))

    (out / "calib").mkdir(parents=True, exist_ok=True)
    plans: list[tuple[list[FrameJob], list[tuple[int, int]]]] = []
    for i, state in enumerate(the_rig.states):
        for side in ("left", "right"):
            (_session_dir(out, state) / side).mkdir(parents=True, exist_ok=True)
        plans.append(plan_session(the_rig, i, revs, azimuths=azimuths))
    n_cal = the_rig.rig.calibration_pairs
    jobs: list[Job] = [CalibrationJob(i) for i in range(n_cal)]
    for frame_jobs, _ in plans:
        jobs.extend(frame_jobs)

    frames: dict[tuple[int, int, int], FrameTruth] = {}
    cals: dict[int, CalibrationTruth] = {}
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="pair", desc=f"synth {out.name}", file=None, dynamic_ncols=True)
    try:
        for job, truth in _results(the_rig, out, jobs, n_workers):
            if isinstance(job, CalibrationJob):
                cals[job.index] = truth
            else:
                frames[(job.state_index, job.revolution, job.azimuth_index)] = truth
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()

    campaign = the_rig.campaign
    write_json(out / "campaign.json", campaign.to_dict())
    target = the_rig.rig.target()
    pairs = tuple(ImagePair(f"calib/left_{i:02d}.png", f"calib/right_{i:02d}.png") for i in range(n_cal))
    write_json(
        out / "calibration-images.json", CalibrationImages(the_rig.rig.image_size, target, pairs).to_dict()
    )
    write_json(out / "calibration.json", the_rig.calibration.to_dict())
    for i, state in enumerate(the_rig.states):
        period = 60.0 / state.rotor_speed_rpm
        n_az = the_rig.rotor.azimuths_per_rev
        session_frames = tuple(
            Frame(
                j.revolution,
                j.azimuth_index,
                j.left,
                j.right,
                round((j.revolution + j.azimuth_index / n_az) * period, 9),
            )
            for j in plans[i][0]
        )
        session = Session(
            campaign=campaign.name,
            label=state.label,
            role=state.role,
            rotor_speed_rpm=state.rotor_speed_rpm,
            collective_deg=state.collective_deg,
            cyclic_deg=state.cyclic_deg,
            azimuths_per_rev=n_az,
            frames=session_frames,
            collective_approach=state.collective_approach,
        )
        write_json(_session_dir(out, state) / "session.json", session.to_dict())
    write_truth(
        out / "truth",
        the_rig,
        revolutions=revs,
        frames=[frames[k] for k in sorted(frames)],
        dropped={the_rig.states[i].label: plans[i][1] for i in range(len(plans))},
        calibration=[cals[i] for i in sorted(cals)],
    )
    if the_rig.rotor.chord_markers:
        from flapscope.synth.torsion import write_torsion_truth

        write_torsion_truth(out / "truth" / "torsion.csv", the_rig, [frames[k] for k in sorted(frames)])
