"""``flapscope stream SOURCE --server URL``: stage 1 next to the cameras, measurements posted live.

The rig's pairs are measured here, at the rig's rate (stage 1 in ``--workers`` processes, each
with its own :class:`flapscope.pipeline.Measurer` built from what the server gives:
GET /api/v1/campaigns/{id}/stage1), and each pair's measurements (its points, a few
kilobytes; with ``--crops`` small PNG crops round its markers, for audit) are posted in
batches to POST /api/v1/sessions/{id}/measurements. A batch goes as soon as a revolution is
complete (so that its live fit is served within a second) or ``--batch`` pairs are waiting.
A batch that fails to arrive (the link dropped, a 5xx) is sent again, the same bytes, until it
is accepted: the server keeps a pair sent twice once (its slot is replaced by the same item:
nothing changes), so nothing is lost and nothing is duplicated. When the source ends the
session is closed (``--keep-open`` leaves it open) and the server runs its final fit.

SOURCE is one of

- a folder being written by the acquisition software: pairs appear as
  ``left/rRRRR_aAA.png`` and ``right/rRRRR_aAA.png`` (the campaign layout of formats.md; TIFF
  ``.tif`` too), RRRR the revolution and AA the azimuth index. A file is taken once it is
  complete: a PNG once its IEND chunk is written, a TIFF once its size has not changed for
  ``--settle`` seconds. The stream ends when the file ``END`` appears in the folder (every pair
  before it is measured) or no new pair came for ``--idle`` seconds;
- ``synthetic:preset=small,seed=0,state=LABEL,revolutions=N[,distinct=K]``: the synthetic
  rig (flapscope.synth) renders the state's frames in memory, in the worker processes; with
  ``distinct`` K only the first K revolutions are rendered and replayed as revolutions 0 to
  N - 1 (revolution r shows rendered revolution r mod K), so that the rate is stage 1's, not
  the renderer's. The server's campaign must be the same preset and seed.

When the server has no scene prior yet (409), the first pairs are measured for it here
(flapscope.pipeline.measure_scene, as the server does from the reference's first frames) and
sent with the first batch.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import multiprocessing
import os
import queue
import re
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from backend.upload_client import Client, UploadFailed, token_of

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

PAIR_NAME = re.compile(r"^r(\d+)_a(\d+)\.(png|tif|tiff)$")
CROP_HALF_PX = 12
MAX_CROPS_A_SIDE = 8


class StreamFailed(RuntimeError):
    """The source or the server failed in a way the stream cannot go on from; says what and where."""


# Sources ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Pair:
    """One pair to measure: its slot, and where a worker finds it (files, or a synthetic frame)."""

    revolution: int
    azimuth_index: int
    time_s: float | None
    left: str = ""
    right: str = ""


@dataclass(frozen=True)
class Synthetic:
    preset: str
    seed: int
    state: str
    revolutions: int
    distinct: int
    azimuths_per_rev: int
    rpm: float

    @classmethod
    def parse(cls, text: str) -> Synthetic:
        from flapscope.synth.rig import SyntheticRig

        opts: dict[str, str] = {}
        for part in filter(None, text.split(",")):
            if "=" not in part:
                raise StreamFailed(f"synthetic source: {part!r} is not key=value")
            k, v = part.split("=", 1)
            opts[k.strip()] = v.strip()
        unknown = set(opts) - {"preset", "seed", "state", "revolutions", "distinct"}
        if unknown:
            raise StreamFailed(f"synthetic source: unknown option(s) {', '.join(sorted(unknown))}")
        if "state" not in opts:
            raise StreamFailed("synthetic source: state=LABEL is needed (a state of the preset)")
        try:
            seed, revs = int(opts.get("seed", "0")), int(opts.get("revolutions", "2"))
            distinct = int(opts.get("distinct", str(revs)))
        except ValueError as exc:
            raise StreamFailed(f"synthetic source: {exc}") from None
        if revs < 1 or not 1 <= distinct <= revs:
            raise StreamFailed("synthetic source: revolutions >= 1 and 1 <= distinct <= revolutions")
        rig = SyntheticRig.from_preset(opts.get("preset", "small"), seed=seed)
        try:
            state = rig.state(opts["state"])
        except (KeyError, ValueError) as exc:
            raise StreamFailed(
                f"synthetic source: no state {opts['state']!r} in preset {opts.get('preset', 'small')!r}: "
                f"{', '.join(s.label for s in rig.states)}"
            ) from exc
        return cls(
            opts.get("preset", "small"),
            seed,
            state.label,
            revs,
            distinct,
            rig.rotor.azimuths_per_rev,
            state.rotor_speed_rpm,
        )

    def pairs(self) -> Iterator[Pair]:
        period = 60.0 / self.rpm
        for rev in range(self.revolutions):
            for az in range(self.azimuths_per_rev):
                yield Pair(rev, az, round((rev + az / self.azimuths_per_rev) * period, 9))


def _complete(path: Path, settle_s: float, sizes: dict[Path, tuple[int, float]]) -> bool:
    """Whether a file the acquisition software writes is complete (module docstring)."""
    try:
        size = path.stat().st_size
    except OSError:
        return False
    if path.suffix == ".png":
        if size < 12:
            return False
        with path.open("rb") as fh:
            fh.seek(size - 12)
            return fh.read(12)[4:8] == b"IEND"
    now = time.monotonic()
    last = sizes.get(path)
    if last is None or last[0] != size:
        sizes[path] = (size, now)
        return False
    return now - last[1] >= settle_s


def folder_pairs(
    root: Path,
    *,
    idle_s: float,
    settle_s: float,
    poll_s: float = 0.05,
    stop: Callable[[], bool] = lambda: False,
) -> Iterator[Pair]:
    """The pairs of a folder being written, each once both its files are complete, in the
    order they complete (module docstring: names, the end)."""
    if not root.is_dir():
        raise StreamFailed(f"{root}: no such folder")
    done: set[tuple[int, int]] = set()
    sizes: dict[Path, tuple[int, float]] = {}
    last_new = time.monotonic()
    while not stop():
        ended = (root / "END").exists()  # looked at before the listing: every pair before it is seen
        found = []
        left_dir = root / "left"
        names = sorted(os.listdir(left_dir)) if left_dir.is_dir() else []
        for name in names:
            m = PAIR_NAME.match(name)
            if m is None:
                continue
            key = (int(m.group(1)), int(m.group(2)))
            if key in done:
                continue
            left, right = left_dir / name, root / "right" / name
            if _complete(left, settle_s, sizes) and _complete(right, settle_s, sizes):
                found.append(Pair(key[0], key[1], None, str(left), str(right)))
                done.add(key)
        yield from sorted(found, key=lambda p: (p.revolution, p.azimuth_index))
        if found:
            last_new = time.monotonic()
            continue
        if ended or time.monotonic() - last_new > idle_s:
            return
        time.sleep(poll_s)


# Stage 1 in the workers ------------------------------------------------------------------

_W: dict[str, Any] = {}


def _init(stage1: dict[str, Any], synthetic: Synthetic | None, crops: bool) -> None:
    """Build the worker's Measurer (and the synthetic rig's frames) once."""
    import cv2

    from flapscope.formats import parse_calibration, parse_campaign
    from flapscope.pipeline import Measurer, ScenePrior

    cv2.setNumThreads(1)
    campaign = parse_campaign(stage1["campaign"], "campaign.json")
    calibration = parse_calibration(stage1["calibration"], "calibration.json")
    _W["measurer"] = Measurer(campaign, calibration, ScenePrior.from_dict(stage1["scene"]))
    _W["crops"] = crops
    _W["frames"] = {}
    if synthetic is not None:
        from flapscope.synth.rig import SyntheticRig

        _W["rig"] = SyntheticRig.from_preset(synthetic.preset, seed=synthetic.seed)
        _W["state"] = _W["rig"].state(synthetic.state)
        _W["distinct"] = synthetic.distinct
        # Frames in memory: every distinct frame rendered before the first is measured.
        for rev in range(synthetic.distinct):
            for az in range(synthetic.azimuths_per_rev):
                _images(Pair(rev, az, None))


def _images(p: Pair) -> tuple[Any, Any]:
    from flapscope.formats.images import decode_image

    if "rig" not in _W:
        with open(p.left, "rb") as fh:
            left = fh.read()
        with open(p.right, "rb") as fh:
            right = fh.read()
        return decode_image(left, p.left), decode_image(right, p.right)
    key = (p.revolution % _W["distinct"], p.azimuth_index)
    if key not in _W["frames"]:
        f = _W["rig"].render_frame(_W["state"], *key)
        _W["frames"][key] = (f.left, f.right)
    frames: tuple[Any, Any] = _W["frames"][key]
    return frames


def _crop_list(left: Any, right: Any, points: dict[str, Any]) -> list[dict[str, Any]]:
    from flapscope.formats.images import encode_png

    out = []
    for side, img, uv in (("left", left, points["uv_left"]), ("right", right, points["uv_right"])):
        h, w = img.shape[:2]
        for u, v in uv[:MAX_CROPS_A_SIDE]:
            x0 = max(0, min(w - 2 * CROP_HALF_PX, round(u) - CROP_HALF_PX))
            y0 = max(0, min(h - 2 * CROP_HALF_PX, round(v) - CROP_HALF_PX))
            png = encode_png(img[y0 : y0 + 2 * CROP_HALF_PX, x0 : x0 + 2 * CROP_HALF_PX])
            out.append({"side": side, "x": int(x0), "y": int(y0), "png": base64.b64encode(png).decode()})
    return out


def _ready(_: int) -> int:
    """A worker's pid once its initializer has run (the pause keeps one worker from answering all)."""
    time.sleep(0.05)
    return os.getpid()


def warm_up(pool: ProcessPoolExecutor, workers: int, *, timeout_s: float = 600.0) -> None:
    """Return once every one of the pool's ``workers`` processes is built (its Measurer, its
    synthetic frames rendered), so that a rate counts stage 1 only."""
    pids: set[int] = set()
    deadline = time.monotonic() + timeout_s
    while len(pids) < workers and time.monotonic() < deadline:
        pids.update(pool.map(_ready, range(2 * workers)))


def measure_pairs(pairs: list[Pair]) -> list[dict[str, Any]]:
    """Stage 1 of a chunk of pairs in a worker: each one's item for the measurements route."""
    from flapscope.formats.images import ImageError
    from flapscope.pipeline import FrameError

    out = []
    m = _W["measurer"]
    for p in pairs:
        item: dict[str, Any] = {"revolution": p.revolution, "azimuth_index": p.azimuth_index}
        if p.time_s is not None:
            item["time_s"] = p.time_s
        name = f"revolution {p.revolution}, azimuth {p.azimuth_index}"
        try:
            left, right = _images(p)
            fp = m.measure(left, right, revolution=p.revolution, azimuth_index=p.azimuth_index, name=name)
            points = fp.to_dict()
            del points["revolution"], points["azimuth_index"]
            item["points"] = points
            if _W["crops"] and fp.n_points:
                item["crops"] = _crop_list(left, right, points)
        except (FrameError, ImageError, OSError) as exc:
            item["error"] = str(exc)
        out.append(item)
    return out


# Posting ---------------------------------------------------------------------------------


@dataclass
class StreamReport:
    session_id: str
    pairs: int = 0
    failed: int = 0
    batches: int = 0
    resent: int = 0
    seconds: float = 0.0
    complete: list[int] = field(default_factory=list)
    closed_job: str | None = None
    scene_measured_here: bool = False
    # Per completed revolution: when its last pair was measured (time.monotonic()), and the
    # seconds from then to its batch's acceptance by the server.
    last_pair_at: dict[int, float] = field(default_factory=dict)
    posted_after_s: dict[int, float] = field(default_factory=dict)

    @property
    def rate(self) -> float:
        return self.pairs / self.seconds if self.seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "session_id": self.session_id,
            "pairs": self.pairs,
            "failed": self.failed,
            "batches": self.batches,
            "resent": self.resent,
            "seconds": round(self.seconds, 3),
            "pairs_per_s": round(self.rate, 1),
            "revolutions_complete": len(self.complete),
            "closed_job": self.closed_job,
            "scene_measured_here": self.scene_measured_here,
        }


class Poster(threading.Thread):
    """Posts batches in order, each until it is accepted: the same bytes again after a dropped
    link or a 5xx (pausing ``backoff_s``, doubling to 5 s), ``give_up_s`` at most for one batch."""

    def __init__(self, client: Client, session_id: str, report: StreamReport, *, give_up_s: float) -> None:
        super().__init__(daemon=True, name="flapscope-stream-poster")
        self.client, self.session_id, self.report, self.give_up_s = client, session_id, report, give_up_s
        self.batches: queue.Queue[tuple[bytes, float, list[int]] | None] = queue.Queue()
        self.error: BaseException | None = None

    def post(self, body: bytes) -> dict[str, Any]:
        url = f"{self.client.server}/api/v1/sessions/{self.session_id}/measurements"
        headers = {"Authorization": f"Bearer {self.client.token}", "Content-Type": "application/json"}
        start, pause, tries = time.monotonic(), self.client.backoff_s, 0
        while True:
            tries += 1
            try:
                req = urllib.request.Request(url, data=body, method="POST", headers=headers)
                with urllib.request.urlopen(req, timeout=60) as r:
                    out: dict[str, Any] = json.loads(r.read())
                    self.report.resent += tries - 1
                    return out
            except urllib.error.HTTPError as exc:
                detail = exc.read().decode("utf-8", "replace")
                if exc.code < 500 and exc.code not in (408, 429):
                    with contextlib.suppress(ValueError, AttributeError):
                        detail = json.loads(detail).get("detail", detail)
                    raise StreamFailed(f"the server refused a batch: {exc.code}: {detail}") from None
            except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
                pass
            if time.monotonic() - start > self.give_up_s:
                raise StreamFailed(
                    f"{self.client.server} did not take a batch for {self.give_up_s:.0f} s ({tries} tries); "
                    f"run again with --session {self.session_id}: what the server has is kept, and pairs "
                    "sent again change nothing"
                )
            time.sleep(pause)
            pause = min(5.0, pause * 2)

    def run(self) -> None:
        try:
            while (job := self.batches.get()) is not None:
                body, measured_at, complete = job
                out = self.post(body)
                self.report.batches += 1
                self.report.complete += out.get("complete", [])
                for rev in complete:
                    self.report.posted_after_s[rev] = time.monotonic() - measured_at
        except BaseException as exc:  # handed to the main thread, which stops the stream
            self.error = exc


# The stream ------------------------------------------------------------------------------


def _chunks(pairs: Iterator[Pair], size: int, azimuths: int) -> Iterator[list[Pair]]:
    """Chunks of ``size`` pairs for the workers, each revolution's last azimuth ending one (so
    that a revolution is complete, and sent, as soon as its last pair is measured)."""
    chunk: list[Pair] = []
    for p in pairs:
        chunk.append(p)
        if len(chunk) >= size or p.azimuth_index == azimuths - 1:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _own_scene(stage1: dict[str, Any], first: list[Pair], synthetic: Synthetic | None) -> dict[str, Any]:
    """Measure the scene from the stream's first pairs, as the server does from the reference's."""
    from flapscope.formats import parse_calibration, parse_campaign
    from flapscope.pipeline import ProcessingError, measure_scene

    saved = dict(_W)
    _W.clear()
    _W["frames"] = {}
    if synthetic is not None:
        from flapscope.synth.rig import SyntheticRig

        _W["rig"] = SyntheticRig.from_preset(synthetic.preset, seed=synthetic.seed)
        _W["state"] = _W["rig"].state(synthetic.state)
        _W["distinct"] = synthetic.distinct
    try:
        images = [_images(p) for p in first]
    except OSError as exc:
        raise StreamFailed(f"the stream's first pairs cannot be read: {exc}") from None
    finally:
        _W.clear()
        _W.update(saved)
    campaign = parse_campaign(stage1["campaign"], "campaign.json")
    calibration = parse_calibration(stage1["calibration"], "calibration.json")
    try:
        scene = measure_scene(campaign, calibration, images, where=f"the stream's first {len(first)} pair(s)")
    except ProcessingError as exc:
        raise StreamFailed(str(exc)) from None
    return scene.to_dict()


def stream(
    pairs: Iterator[Pair],
    client: Client,
    session_id: str,
    campaign_id: str,
    *,
    synthetic: Synthetic | None = None,
    workers: int = 2,
    batch: int = 50,
    crops: bool = False,
    close: bool = True,
    give_up_s: float = 120.0,
    out: Any = None,
    progress_every_s: float = 2.0,
) -> StreamReport:
    """Measure every pair of ``pairs`` in ``workers`` processes and post them to the session;
    close it at the end unless ``close`` is False. The report's rate counts from the first pair
    measured to the last accepted."""
    from flapscope.pipeline.frames import PROBE_FRAMES

    report = StreamReport(session_id)
    _status, stage1 = client.call("GET", f"/api/v1/campaigns/{campaign_id}/stage1?scene=optional")
    scene_body: dict[str, Any] | None = None
    first: list[Pair] = []
    if stage1["scene"] is None:
        for p in pairs:
            first.append(p)
            if len(first) >= PROBE_FRAMES:
                break
        scene_body = _own_scene(stage1, first, synthetic)
        stage1 = {**stage1, "scene": scene_body}
        report.scene_measured_here = True

    def all_pairs() -> Iterator[Pair]:
        yield from first
        yield from pairs

    poster = Poster(client, session_id, report, give_up_s=give_up_s)
    poster.start()
    pending: list[dict[str, Any]] = []
    n_az = int(stage1["campaign"]["azimuths_per_rev"])
    seen: dict[int, set[int]] = {}
    t0: float | None = None
    last_print = time.monotonic()

    def flush(complete: list[int]) -> None:
        nonlocal pending, scene_body
        if not pending:
            return
        for i in range(0, len(pending), batch):
            part = pending[i : i + batch]
            body: dict[str, Any] = {"frames": part}
            if scene_body is not None:
                body["scene"], scene_body = scene_body, None
            tail = complete if i + batch >= len(pending) else []
            poster.batches.put((json.dumps(body, separators=(",", ":")).encode(), time.monotonic(), tail))
        pending = []

    def take(items: list[dict[str, Any]]) -> None:
        nonlocal t0, last_print
        if t0 is None:
            t0 = time.monotonic()
        complete = []
        moved_on = False  # a pair of a later revolution: the rig moved on, so send what waits
        for it in items:
            if pending and it["revolution"] > max(seen, default=-1):
                moved_on = True
            report.pairs += 1
            report.failed += "error" in it
            got = seen.setdefault(it["revolution"], set())
            got.add(it["azimuth_index"])
            if len(got) == n_az:
                complete.append(it["revolution"])
                report.last_pair_at[it["revolution"]] = time.monotonic()
            pending.append(it)
        if complete or moved_on or len(pending) >= batch:
            flush(complete)
        if poster.error is not None:
            raise poster.error
        if out is not None and time.monotonic() - last_print > progress_every_s:
            last_print = time.monotonic()
            print(
                f"{report.pairs} pairs, {report.pairs / (last_print - t0):.1f} pairs/s", file=out, flush=True
            )

    chunk_size = 4
    init = (stage1, synthetic, crops)
    try:
        if workers <= 1:
            _init(*init)
            for chunk in _chunks(all_pairs(), chunk_size, n_az):
                take(measure_pairs(chunk))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init, initargs=init) as pool:
                warm_up(pool, workers)  # every worker built before the clock starts
                futures: list[Any] = []
                for chunk in _chunks(all_pairs(), chunk_size, n_az):
                    futures.append(pool.submit(measure_pairs, chunk))
                    while futures and (futures[0].done() or len(futures) > 4 * workers):
                        take(futures.pop(0).result())
                for f in futures:
                    take(f.result())
        flush([])
    finally:
        poster.batches.put(None)
        poster.join()
    if poster.error is not None:
        raise poster.error
    report.seconds = time.monotonic() - (t0 or time.monotonic())
    if close:
        _, job = client.call("POST", f"/api/v1/sessions/{session_id}/close")
        report.closed_job = job["job_id"]
    return report


def open_session(client: Client, campaign_id: str, session_json: Path) -> str:
    """Open a stream for the session.json at ``session_json`` (its frames are dropped: they come live)."""
    try:
        spec = json.loads(session_json.read_text())
    except (OSError, ValueError) as exc:
        raise StreamFailed(f"{session_json}: cannot be read as JSON: {exc}") from None
    if not isinstance(spec, dict):
        raise StreamFailed(f"{session_json}: must be a session.json object")
    _, opened = client.json("POST", f"/api/v1/campaigns/{campaign_id}/streams", {**spec, "frames": []})
    return str(opened["id"])


def _run(args: argparse.Namespace) -> int:
    token = token_of(args)
    if not token:
        return 2
    if bool(args.session) == bool(args.campaign):
        print("error: pass either --session ID or --campaign ID with --session-json FILE", file=sys.stderr)
        return 2
    if args.campaign and not args.session_json:
        print("error: --campaign needs --session-json FILE (the session to open)", file=sys.stderr)
        return 2
    client = Client(args.server, token, retries=args.retries, backoff_s=args.backoff)
    try:
        synthetic = (
            Synthetic.parse(args.source[len("synthetic:") :])
            if args.source.startswith("synthetic:")
            else None
        )
        if args.session:
            _, s = client.call("GET", f"/api/v1/sessions/{args.session}")
            session_id, campaign_id = str(s["id"]), str(s["campaign_id"])
        else:
            campaign_id = args.campaign
            session_id = open_session(client, campaign_id, Path(args.session_json))
        pairs = (
            synthetic.pairs()
            if synthetic is not None
            else folder_pairs(Path(args.source), idle_s=args.idle, settle_s=args.settle)
        )
        report = stream(
            pairs,
            client,
            session_id,
            campaign_id,
            synthetic=synthetic,
            workers=args.workers,
            batch=args.batch,
            crops=args.crops,
            close=not args.keep_open,
            out=None if args.quiet else sys.stderr,
        )
    except (StreamFailed, UploadFailed) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(
        f"session {report.session_id}: {report.pairs} pairs ({report.failed} not measurable) in "
        f"{report.seconds:.1f} s: {report.rate:.1f} pairs/s; {len(report.complete)} revolutions complete"
        + (f"; closed, final fit job {report.closed_job}" if report.closed_job else ""),
        file=sys.stderr,
    )
    if args.json:
        print(json.dumps(report.to_dict()))
    return 0


def register_stream(subparsers: SubParsers) -> None:
    """Add ``flapscope stream``."""
    p = subparsers.add_parser(
        "stream",
        help="measure a rig's pairs as they come (stage 1 here) and post the measurements to a server",
        description=__doc__.split("\n\n", 1)[1].split("SOURCE is one of", 1)[0].strip() if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("source", metavar="SOURCE", help="a folder being written, or synthetic:key=value,...")
    p.add_argument("--server", required=True, metavar="URL", help="the API, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", default="", help="an API token (default: $FLAPSCOPE_TOKEN)")
    p.add_argument("--campaign", default="", metavar="ID", help="open a new stream in this campaign")
    p.add_argument(
        "--session-json", default="", metavar="FILE", help="the session.json to open (with --campaign)"
    )
    p.add_argument("--session", default="", metavar="ID", help="post to this open stream instead")
    p.add_argument(
        "--crops", action="store_true", help="send small PNG crops round each pair's markers, for audit"
    )
    p.add_argument("--workers", type=int, default=2, help="stage-1 processes (default 2)")
    p.add_argument("--batch", type=int, default=50, help="pairs a request carries at most (default 50)")
    p.add_argument(
        "--idle", type=float, default=10.0, help="a folder's stream ends after this long without a pair"
    )
    p.add_argument(
        "--settle", type=float, default=0.5, help="a TIFF is complete once its size held this long"
    )
    p.add_argument("--keep-open", action="store_true", help="do not close the session at the end")
    p.add_argument(
        "--retries", type=int, default=5, help="tries of a request that fails to connect (default 5)"
    )
    p.add_argument("--backoff", type=float, default=0.2, help="seconds before the first retry, doubling")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--json", action="store_true", help="print the report as JSON at the end")
    p.set_defaults(handler=_run)
