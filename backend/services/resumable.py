"""Resumable uploads, S3-style multipart: create, put parts with their checksums, complete.

An upload is one archive the ordinary routes take (a campaign's zip, or one session's), sent
in parts of ``part_size`` bytes that may come in any order, again, or after the connection
dropped. Its id is derived from what it uploads (kind, campaign, size, SHA-256), so creating
it again (after an interruption, from another process) finds it with the parts it has: the
client sends only the missing ones. Everything lives in the storage under ``uploads/<id>/``
(a folder, or the object store that every API process shares), never in memory:

```
uploads/<id>/upload.json                     what is uploaded: kind, campaign, size, sha256, part size
uploads/<id>/parts/<number:05d>-<sha256>     each part received whole and checked
uploads/<id>/incoming/<number:05d>-<random>  a part while it arrives (moved once checked)
uploads/<id>/completing                      set while it is being completed
```

Completing assembles the parts, in order, into one file on local disk (checked against the
declared size and SHA-256), then hands it to the ingest checks of the ordinary routes
(:mod:`backend.services.ingest`): what they refuse is refused the same way, and the upload
and its parts are removed whatever the outcome, so nothing is kept on refusal. An archive the
server already holds (a campaign's, or a session's of that campaign, by SHA-256) is not sent
again: creating its upload answers what holds it.
"""

from __future__ import annotations

import hashlib
import json
import math
import posixpath
import re
import secrets
import tempfile
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from anyio import to_thread
from sqlalchemy import select
from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.errors import BadUpload, Conflict, InvalidContent, NotFound, UploadTooLarge
from backend.models import Campaign, Job, Session
from backend.settings import Settings
from backend.storage import Storage

Kind = Literal["campaign", "session"]
SHA256 = re.compile(r"^[0-9a-f]{64}$")
_PART = re.compile(r"^(\d{5})-([0-9a-f]{64})$")
#: A completion older than this is taken to have died with its process: it may be started again.
COMPLETING_STALE_S = 3600.0
MAX_PARTS = 10_000
_WRITE_BYTES = 1 << 20  # a part is written to the storage a MiB at a time


@dataclass(frozen=True)
class Part:
    number: int
    size: int
    sha256: str


@dataclass(frozen=True)
class Upload:
    id: str
    kind: Kind
    campaign_id: str | None
    size: int
    sha256: str
    part_size: int

    @property
    def part_count(self) -> int:
        return max(1, math.ceil(self.size / self.part_size))

    def expected_size(self, number: int) -> int:
        """Every part is ``part_size`` bytes but the last, which holds the rest."""
        if number < self.part_count:
            return self.part_size
        return self.size - (self.part_count - 1) * self.part_size

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "campaign_id": self.campaign_id,
            "size": self.size,
            "sha256": self.sha256,
            "part_size": self.part_size,
        }


def upload_id(kind: Kind, campaign_id: str | None, size: int, sha256: str) -> str:
    """The id of the upload of this content to this target: the same every time it is asked for."""
    return hashlib.sha256(
        f"flapscope-upload/1:{kind}:{campaign_id or ''}:{size}:{sha256}".encode()
    ).hexdigest()[:32]


def _base(uid: str) -> str:
    return f"uploads/{uid}"


def _load(storage: Storage, uid: str) -> Upload:
    try:
        data = json.loads(storage.get(f"{_base(uid)}/upload.json"))
    except Exception as exc:  # missing, or not ours
        raise NotFound(
            f"no upload {uid!r}: it was completed, aborted, or never created (POST /api/v1/uploads)"
        ) from exc
    return Upload(
        data["id"],
        data["kind"],
        data["campaign_id"],
        int(data["size"]),
        data["sha256"],
        int(data["part_size"]),
    )


def parts(storage: Storage, upload: Upload) -> list[Part]:
    """The parts received whole and checked, by number."""
    found: dict[int, list[Part]] = {}
    prefix = f"{_base(upload.id)}/parts"
    for key, size in storage.sizes(prefix).items():
        m = _PART.match(posixpath.basename(key))
        if m is None:
            continue
        number = int(m[1])
        found.setdefault(number, []).append(Part(number, size, m[2]))
    out = []
    for number in sorted(found):
        good = [p for p in found[number] if p.size == upload.expected_size(number)]
        out.extend(good[:1])
    return out


def held_by(db: DB, kind: Kind, campaign_id: str | None, sha256: str) -> dict[str, Any] | None:
    """What already holds an archive of this SHA-256: the campaign, or the campaign's session
    (with its latest job), as the ordinary upload route would have answered; None if nothing."""
    if kind == "campaign":
        campaign = db.scalars(select(Campaign).where(Campaign.archive_sha256 == sha256)).first()
        if campaign is None:
            return None
        sessions = db.scalars(select(Session).where(Session.campaign_id == campaign.id)).all()
        return {
            "id": campaign.id,
            "name": campaign.name,
            "sessions": [{"id": s.id, "label": s.label, "job_id": _latest_job(db, s.id)} for s in sessions],
        }
    session = db.scalars(
        select(Session).where(Session.campaign_id == campaign_id, Session.archive_sha256 == sha256)
    ).first()
    if session is None:
        return None
    return {"id": session.id, "label": session.label, "job_id": _latest_job(db, session.id)}


def _latest_job(db: DB, session_id: str) -> str | None:
    job = db.scalars(select(Job).where(Job.session_id == session_id).order_by(Job.created_at.desc())).first()
    return None if job is None else job.id


def create(
    db: DB,
    storage: Storage,
    settings: Settings,
    *,
    kind: Kind,
    campaign_id: str | None,
    size: int,
    sha256: str,
) -> tuple[Upload | None, dict[str, Any] | None]:
    """The upload of this archive (made, or found with its parts), or what already holds it."""
    sha256 = sha256.lower()
    if not SHA256.match(sha256):
        raise InvalidContent("sha256: must be the archive's SHA-256, 64 hex digits")
    if size < 1:
        raise InvalidContent("size: an archive has at least one byte")
    if size > settings.max_resumable_upload_bytes:
        raise UploadTooLarge(
            f"size: {size} bytes is more than the limit of {settings.max_resumable_upload_bytes} bytes "
            "(FLAPSCOPE_MAX_RESUMABLE_UPLOAD_BYTES)"
        )
    if kind == "session":
        if campaign_id is None:
            raise InvalidContent("campaign_id: a session's upload names its campaign")
        if repo.get_campaign(db, campaign_id) is None:
            raise NotFound(f"no campaign {campaign_id!r}")
    elif campaign_id is not None:
        raise InvalidContent("campaign_id: a campaign's upload names no campaign")
    held = held_by(db, kind, campaign_id, sha256)
    if held is not None:
        return None, held
    part_size = settings.resumable_part_bytes
    if math.ceil(size / part_size) > MAX_PARTS:
        part_size = math.ceil(size / MAX_PARTS)
    upload = Upload(upload_id(kind, campaign_id, size, sha256), kind, campaign_id, size, sha256, part_size)
    key = f"{_base(upload.id)}/upload.json"
    if not storage.exists(key):
        storage.put(key, json.dumps(upload.to_dict()).encode())
    return _load(storage, upload.id), None


def get(storage: Storage, uid: str) -> Upload:
    return _load(storage, uid)


async def put_part(
    storage: Storage, uid: str, number: int, sha256: str, body: AsyncIterator[bytes], *, declared: int | None
) -> Part:
    """Receive part ``number``: streamed to the storage as it arrives, checked (its size, its
    SHA-256), then kept under its checksum, replacing any earlier copy of that part."""
    upload = _load(storage, uid)
    sha256 = sha256.lower()
    if not SHA256.match(sha256):
        raise InvalidContent("the part's SHA-256 (header X-Part-SHA256) must be 64 hex digits")
    if not 1 <= number <= upload.part_count:
        raise InvalidContent(f"part number {number} is outside 1..{upload.part_count} for this upload")
    want = upload.expected_size(number)
    if declared is not None and declared != want:
        raise InvalidContent(
            f"part {number} must be {want} bytes (part_size {upload.part_size}), not {declared}"
        )
    incoming = f"{_base(uid)}/incoming/{number:05d}-{secrets.token_hex(8)}"
    h = hashlib.sha256()
    got = 0
    buf = bytearray()
    try:
        out = await to_thread.run_sync(storage.open_write, incoming)
        try:
            async for chunk in body:
                got += len(chunk)
                if got > want:
                    raise InvalidContent(f"part {number} is longer than its {want} bytes")
                h.update(chunk)
                buf += chunk
                if len(buf) >= _WRITE_BYTES:  # written from a thread: the event loop never waits on disk
                    await to_thread.run_sync(out.write, bytes(buf))
                    buf.clear()
            if buf:
                await to_thread.run_sync(out.write, bytes(buf))
        finally:
            await to_thread.run_sync(out.close)
        if got != want:
            raise InvalidContent(
                f"part {number} has {got} bytes; it must have {want} (the connection dropped?)"
            )
        if h.hexdigest() != sha256:
            raise InvalidContent(
                f"part {number} does not match its SHA-256: {h.hexdigest()} received, {sha256} declared; send it again"
            )
        final = f"{_base(uid)}/parts/{number:05d}-{sha256}"
        await to_thread.run_sync(storage.move, incoming, final)
    finally:
        await to_thread.run_sync(storage.delete, incoming)
    await to_thread.run_sync(_drop_other_copies, storage, uid, number, sha256)
    return Part(number, want, sha256)


def _drop_other_copies(storage: Storage, uid: str, number: int, sha256: str) -> None:
    for p in storage.keys(f"{_base(uid)}/parts"):
        name = posixpath.basename(p)
        if name.startswith(f"{number:05d}-") and name != f"{number:05d}-{sha256}":
            storage.delete(p)


def abort(storage: Storage, uid: str) -> None:
    _load(storage, uid)
    storage.delete_prefix(_base(uid))


def assemble(storage: Storage, settings: Settings, uid: str) -> tuple[Upload, Path]:
    """Claim the upload and assemble its parts into one local file, checked whole; the caller
    hands it to the ingest and then calls :func:`finish`. Conflict while another completes it."""
    upload = _load(storage, uid)
    marker = f"{_base(uid)}/completing"
    if storage.exists(marker):
        started = float(storage.get(marker).decode() or 0)
        if time.time() - started < COMPLETING_STALE_S:
            raise Conflict(
                "this upload is being completed already; POST /api/v1/uploads again with the same "
                "sha256 to get what holds it once it is kept"
            )
    have = {p.number: p for p in parts(storage, upload)}
    missing = [n for n in range(1, upload.part_count + 1) if n not in have]
    if missing:
        shown = ", ".join(map(str, missing[:20])) + (" ..." if len(missing) > 20 else "")
        raise Conflict(f"parts missing: {shown} of 1..{upload.part_count}; PUT them, then complete")
    storage.put(marker, str(time.time()).encode())
    folder = settings.var_dir / "uploads"
    folder.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f"{uid}-", suffix=".zip", dir=folder)
    path = Path(name)
    h = hashlib.sha256()
    try:
        with open(fd, "wb") as out:
            for n in range(1, upload.part_count + 1):
                storage.copy_to(f"{_base(uid)}/parts/{n:05d}-{have[n].sha256}", out, h)
        if h.hexdigest() != upload.sha256:
            raise BadUpload(
                f"the assembled archive's SHA-256 is {h.hexdigest()}, not the {upload.sha256} the upload "
                "was created with: nothing was kept; upload it again"
            )
    except BaseException:
        path.unlink(missing_ok=True)
        finish(storage, uid)
        raise
    return upload, path


def finish(storage: Storage, uid: str, path: Path | None = None) -> None:
    """Remove the upload, its parts and the assembled file: kept or refused, nothing stays."""
    if path is not None:
        path.unlink(missing_ok=True)
    storage.delete_prefix(_base(uid))
