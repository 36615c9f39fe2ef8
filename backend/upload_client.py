"""``flapscope upload CAMPAIGN_DIR --server URL [--token ...]``: a campaign sent session by session
through the resumable uploads (POST /api/v1/uploads), with a progress bar.

The campaign (campaign.json and its calibration) goes first, then each session, each as a zip
made the same way every time (entries in order, fixed dates, stored), so that the same folder
gives the same bytes and the same SHA-256: the server answers at once for what it holds
already (nothing is sent again), and for an upload cut off it says which parts it has, so
that only the others are sent. A part that fails is retried with a growing pause; when the
server stays out of reach the command stops, saying to run it again, which resumes.
Only the standard library speaks HTTP here: the command needs nothing the platform does not.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import sys
import tempfile
import time
import urllib.error
import urllib.request
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

FIXED_DATE = (1980, 1, 1, 0, 0, 0)
_CHUNK = 1 << 20


class UploadFailed(RuntimeError):
    """The server refused (its reason), or could not be reached after the retries."""


def deterministic_zip(out: Path, files: Iterable[tuple[Path, str]]) -> tuple[int, str]:
    """Write ``files`` (local path, name in the zip), in name order, stored, with fixed dates and
    modes: the same files give the same bytes. Its size and SHA-256."""
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        for local, name in sorted(files, key=lambda f: f[1]):
            info = zipfile.ZipInfo(name, FIXED_DATE)
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            with local.open("rb") as src, zf.open(info, "w", force_zip64=True) as dst:
                while block := src.read(_CHUNK):
                    dst.write(block)
    h = hashlib.sha256()
    with out.open("rb") as fh:
        while block := fh.read(_CHUNK):
            h.update(block)
    return out.stat().st_size, h.hexdigest()


class Client:
    """The API at ``server`` with ``token``; each request retried ``retries`` times on a dropped
    connection or a 5xx, ``backoff_s`` doubling between tries."""

    def __init__(self, server: str, token: str, *, retries: int = 5, backoff_s: float = 1.0) -> None:
        self.server = server.rstrip("/")
        self.token = token
        self.retries = retries
        self.backoff_s = backoff_s

    def call(
        self, method: str, path: str, *, body: bytes | None = None, headers: dict[str, str] | None = None
    ) -> tuple[int, Any]:
        h = {"Authorization": f"Bearer {self.token}", **(headers or {})}
        last: Exception | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(self.backoff_s * 2 ** (attempt - 1))
            req = urllib.request.Request(f"{self.server}{path}", data=body, method=method, headers=h)
            try:
                with urllib.request.urlopen(req, timeout=600) as r:
                    raw = r.read()
                    return r.status, json.loads(raw) if raw else None
            except urllib.error.HTTPError as exc:
                detail = exc.read().decode("utf-8", "replace")
                if exc.code >= 500:
                    last = UploadFailed(f"{method} {path}: {exc.code} {detail[:300]}")
                    continue
                with contextlib.suppress(ValueError, AttributeError):
                    detail = json.loads(detail).get("detail", detail)
                raise UploadFailed(f"{method} {path}: {exc.code}: {detail}") from exc
            except (urllib.error.URLError, ConnectionError, TimeoutError, OSError) as exc:
                last = exc
        raise UploadFailed(
            f"{self.server} could not be reached ({type(last).__name__}: {last}) after {self.retries} retries; "
            "run the same command again to resume: what the server has is not sent again"
        )

    def json(self, method: str, path: str, data: dict[str, Any]) -> tuple[int, Any]:
        return self.call(
            method, path, body=json.dumps(data).encode(), headers={"Content-Type": "application/json"}
        )


def _part_sha(path: Path, offset: int, size: int) -> tuple[bytes, str]:
    with path.open("rb") as fh:
        fh.seek(offset)
        data = fh.read(size)
    return data, hashlib.sha256(data).hexdigest()


def send_archive(
    client: Client, path: Path, *, kind: str, campaign_id: str | None, desc: str, progress: bool
) -> tuple[dict[str, Any], bool]:
    """Upload one archive resumably; what holds it on the server, and whether it was sent (False:
    the server held it already)."""
    from tqdm import tqdm

    size = path.stat().st_size
    sha = _sha(path)
    _, up = client.json(
        "POST", "/api/v1/uploads", {"kind": kind, "campaign_id": campaign_id, "size": size, "sha256": sha}
    )
    if up.get("held") is not None:
        return up["held"], False
    have = {p["number"]: p["sha256"] for p in up["parts"]}
    part_size, count = int(up["part_size"]), int(up["part_count"])
    held = sum(int(p["size"]) for p in up["parts"])
    with tqdm(
        total=size, initial=held, unit="B", unit_scale=True, desc=desc, disable=not progress, file=sys.stderr
    ) as bar:
        for n in range(1, count + 1):
            offset = (n - 1) * part_size
            length = min(part_size, size - offset)
            data, part_sha = _part_sha(path, offset, length)
            if have.get(n) == part_sha:
                continue
            client.call(
                "PUT",
                f"/api/v1/uploads/{up['id']}/parts/{n}",
                body=data,
                headers={"Content-Type": "application/octet-stream", "X-Part-SHA256": part_sha},
            )
            bar.update(length)
    try:
        _, result = client.call("POST", f"/api/v1/uploads/{up['id']}/complete")
    except UploadFailed as exc:
        if ": 409:" not in str(exc) or "being completed" not in str(exc):
            raise
        result = _wait_held(client, kind, campaign_id, size, sha)
    return result, True


def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        while block := fh.read(_CHUNK):
            h.update(block)
    return h.hexdigest()


def _wait_held(client: Client, kind: str, campaign_id: str | None, size: int, sha: str) -> dict[str, Any]:
    """Another request is completing this upload: ask until the server holds the archive."""
    for _ in range(600):
        _, up = client.json(
            "POST", "/api/v1/uploads", {"kind": kind, "campaign_id": campaign_id, "size": size, "sha256": sha}
        )
        if up.get("held") is not None:
            return dict(up["held"])
        time.sleep(1.0)
    raise UploadFailed("the server did not finish completing the upload within 10 minutes")


def campaign_files(root: Path) -> tuple[list[tuple[Path, str]], list[tuple[str, list[tuple[Path, str]]]]]:
    """The campaign archive's files and, per session (by label), its archive's files: each spec
    file and the images it names, checked first (``flapscope validate``'s checks)."""
    from flapscope.formats import CalibrationImages, read_campaign

    cb = read_campaign(root)
    spec = cb.campaign
    top = [(root / "campaign.json", "campaign.json"), (root / spec.calibration, spec.calibration)]
    if isinstance(cb.calibration, CalibrationImages):
        base = Path(spec.calibration).parent
        for p in cb.calibration.pairs:
            for name in (p.left, p.right):
                rel = (base / name).as_posix()
                top.append((root / rel, rel))
    sessions = []
    for entry in cb.sessions:
        folder = root / entry.folder
        names = {"session.json"} | {n for f in entry.session.frames for n in (f.left, f.right)}
        sessions.append((entry.session.label, [(folder / n, n) for n in sorted(names)]))
    return top, sessions


def upload_campaign(
    root: Path, client: Client, *, progress: bool = True, out: Any = sys.stdout
) -> dict[str, Any]:
    """Send the campaign, then each session; what the server holds (campaign id, sessions)."""
    top, sessions = campaign_files(root)
    with tempfile.TemporaryDirectory(prefix="flapscope-upload-") as tmp:
        z = Path(tmp) / "campaign.zip"
        deterministic_zip(z, top)
        campaign, sent = send_archive(
            client, z, kind="campaign", campaign_id=None, desc="campaign", progress=progress
        )
        z.unlink()
        print(
            f"campaign {campaign['name']!r} {campaign['id']}: {'sent' if sent else 'already on the server'}",
            file=out,
        )
        done = []
        for label, files in sessions:
            z = Path(tmp) / "session.zip"
            deterministic_zip(z, files)
            held, sent = send_archive(
                client, z, kind="session", campaign_id=campaign["id"], desc=label, progress=progress
            )
            z.unlink()
            print(
                f"  session {label!r} {held['id']}: {'sent' if sent else 'already on the server'}, job {held['job_id']}",
                file=out,
            )
            done.append({**held, "sent": sent})
    return {"id": campaign["id"], "name": campaign["name"], "sessions": done}


def token_of(args: argparse.Namespace) -> str:
    """The command's API token: --token, else $FLAPSCOPE_TOKEN; "" (said on stderr) if neither."""
    token: str = args.token or os.environ.get("FLAPSCOPE_TOKEN", "")
    if not token:
        print(
            "error: no token: pass --token or set FLAPSCOPE_TOKEN (flapscope token create NAME)",
            file=sys.stderr,
        )
    return token


def _run(args: argparse.Namespace) -> int:
    token = token_of(args)
    if not token:
        return 2
    root = Path(args.campaign_dir)
    if not (root / "campaign.json").is_file():
        print(
            f"error: {root}: no campaign.json (a campaign folder, formats.md Exports layout)", file=sys.stderr
        )
        return 2
    from flapscope.formats import FormatError

    client = Client(args.server, token, retries=args.retries, backoff_s=args.backoff)
    try:
        result = upload_campaign(root, client, progress=not args.quiet)
    except FormatError as exc:
        print(f"{root}: {len(exc.issues)} problem(s):", file=sys.stderr)
        for issue in exc.issues:
            print(f"  {issue}", file=sys.stderr)
        return 1
    except UploadFailed as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    return 0


def register_upload(subparsers: SubParsers) -> None:
    """Add ``flapscope upload``."""
    p = subparsers.add_parser(
        "upload",
        help="send a campaign folder to a Flapscope server, session by session, resumably",
        description=(
            "Send CAMPAIGN_DIR (campaign.json, its calibration, sessions/<label>/) to the server at URL "
            "through its resumable uploads: the campaign first, then each session, with a progress bar. "
            "What the server holds already (by SHA-256) is not sent again; an upload that was cut off "
            "resumes where it stopped when the command is run again."
        ),
    )
    p.add_argument("campaign_dir", metavar="CAMPAIGN_DIR", help="the campaign folder")
    p.add_argument("--server", required=True, metavar="URL", help="the API, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", default="", help="an API token (default: $FLAPSCOPE_TOKEN)")
    p.add_argument(
        "--retries", type=int, default=5, help="tries of a request that fails to connect (default 5)"
    )
    p.add_argument(
        "--backoff", type=float, default=1.0, help="seconds before the first retry, doubling (default 1)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print what the server holds as JSON at the end")
    p.set_defaults(handler=_run)
