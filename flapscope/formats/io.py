"""Read spec files from folders and archives, check the files they name, and write them."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flapscope.formats.bundle import Bundle, ZipBundle, enter_single_root, open_bundle
from flapscope.formats.errors import FormatError, FormatIssue
from flapscope.formats.exports import write_text
from flapscope.formats.fields import load_json_object
from flapscope.formats.models import (
    CALIBRATION_FORMAT,
    CALIBRATION_IMAGES_FORMAT,
    Calibration,
    CalibrationImages,
    Campaign,
    Session,
)
from flapscope.formats.parse import (
    parse_calibration,
    parse_calibration_images,
    parse_campaign,
    parse_session,
)

SESSION_FILE = "session.json"
CAMPAIGN_FILE = "campaign.json"

# Leading bytes of the image types a session may name (PNG, TIFF both byte orders; JPEG too,
# since Flapscope may accept more than the spec).
_IMAGE_MAGIC = (b"\x89PNG\r\n\x1a\n", b"II*\x00", b"MM\x00*", b"\xff\xd8\xff")


def _display(bundle: Bundle, path: str) -> str:
    return f"{bundle.name}/{path}" if bundle.name else path


def read_json(bundle: Bundle, path: str, display: str | None = None) -> dict[str, Any]:
    """The JSON object stored at ``path`` in ``bundle``; FormatError if absent or not JSON."""
    name = display or _display(bundle, path)
    if not bundle.exists(path):
        raise FormatError.single(name, "", "is missing")
    return load_json_object(bundle.read_bytes(path), name)


def check_images(
    bundle: Bundle, named: list[tuple[str, str]], file: str, *, magic: bool = True
) -> list[FormatIssue]:
    """Issues for named images (``(field, path)`` pairs) absent from ``bundle`` or not images."""
    issues: list[FormatIssue] = []
    for fld, path in named:
        if not bundle.exists(path):
            issues.append(FormatIssue(file, fld, f"{path!r} is not in the bundle"))
        elif magic:
            head = bundle.read_head(path, 8)
            if not any(head.startswith(m) for m in _IMAGE_MAGIC):
                issues.append(FormatIssue(file, fld, f"{path!r} is not a PNG or TIFF image"))
    return issues


def session_images(session: Session) -> list[tuple[str, str]]:
    return [
        (f"frames[{i}].{side}", getattr(fr, side))
        for i, fr in enumerate(session.frames)
        for side in ("left", "right")
    ]


def read_session(bundle: Bundle, *, display: str | None = None, check_files: bool = True) -> Session:
    """The session of a session bundle, with every image it names checked to be present."""
    name = display or _display(bundle, SESSION_FILE)
    session = parse_session(read_json(bundle, SESSION_FILE, name), name)
    if check_files:
        issues = check_images(bundle, session_images(session), name)
        if issues:
            raise FormatError(issues)
    return session


def read_calibration_file(
    bundle: Bundle, path: str, *, display: str | None = None, check_files: bool = True
) -> Calibration | CalibrationImages:
    """A solved calibration or a calibration-images file, told apart by its ``format``."""
    name = display or _display(bundle, path)
    obj = read_json(bundle, path, name)
    tag = obj.get("format")
    if isinstance(tag, str) and tag.startswith(CALIBRATION_IMAGES_FORMAT.rsplit("/", 1)[0] + "/"):
        images = parse_calibration_images(obj, name)
        if check_files:
            base = path.rsplit("/", 1)[0] if "/" in path else ""
            sub = bundle.sub(base) if base else bundle
            named = [
                (f"pairs[{i}].{side}", getattr(p, side))
                for i, p in enumerate(images.pairs)
                for side in ("left", "right")
            ]
            issues = check_images(sub, named, name)
            if issues:
                raise FormatError(issues)
        return images
    if isinstance(tag, str) and tag.startswith(CALIBRATION_FORMAT.rsplit("/", 1)[0] + "/"):
        return parse_calibration(obj, name)
    raise FormatError.single(
        name,
        "format",
        f"{tag!r} is neither {CALIBRATION_FORMAT!r} nor {CALIBRATION_IMAGES_FORMAT!r}",
    )


@dataclass
class SessionEntry:
    """A session of a campaign folder and the bundle that holds its images."""

    session: Session
    bundle: Bundle
    folder: str


@dataclass
class CampaignBundle:
    """A whole campaign folder (formats.md, Exports layout), read and checked."""

    campaign: Campaign
    bundle: Bundle
    calibration: Calibration | CalibrationImages
    calibration_bundle: Bundle
    sessions: list[SessionEntry] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def reference(self) -> SessionEntry | None:
        refs = [s for s in self.sessions if s.session.role == "reference"]
        return refs[0] if refs else None

    def session(self, label: str) -> SessionEntry:
        for s in self.sessions:
            if s.session.label == label:
                return s
        raise KeyError(label)


def read_campaign(source: Path | str | Bundle, *, check_files: bool = True) -> CampaignBundle:
    """Read a campaign folder or zip; raise FormatError listing every problem of every file."""
    bundle: Bundle
    bundle = open_bundle(source) if isinstance(source, (str, Path)) else source
    issues: list[FormatIssue] = []
    # Messages name files relative to the campaign folder, as a user sees it.
    campaign = parse_campaign(read_json(bundle, CAMPAIGN_FILE, CAMPAIGN_FILE), CAMPAIGN_FILE)

    calibration: Calibration | CalibrationImages | None = None
    cal_dir = campaign.calibration.rsplit("/", 1)[0] if "/" in campaign.calibration else ""
    try:
        calibration = read_calibration_file(
            bundle, campaign.calibration, display=campaign.calibration, check_files=check_files
        )
    except FormatError as exc:
        issues.extend(exc.issues)
    if isinstance(calibration, CalibrationImages):
        _check_calibration_images_paths(calibration, campaign.calibration, issues)

    sessions: list[SessionEntry] = []
    folders = sorted(
        {p.split("/")[1] for p in bundle.files() if p.startswith("sessions/") and p.count("/") >= 2}
    )
    for folder in folders:
        rel = f"sessions/{folder}"
        name = f"{rel}/{SESSION_FILE}"
        sub = bundle.sub(rel)
        if not sub.exists(SESSION_FILE):
            issues.append(FormatIssue(name, "", "is missing: every folder under sessions/ holds one session"))
            continue
        try:
            session = read_session(sub, display=name, check_files=check_files)
        except FormatError as exc:
            issues.extend(exc.issues)
            continue
        if session.label != folder:
            issues.append(
                FormatIssue(name, "label", f"{session.label!r} differs from its folder name {folder!r}")
            )
        if session.campaign != campaign.name:
            issues.append(
                FormatIssue(
                    name, "campaign", f"{session.campaign!r} is not this campaign ({campaign.name!r})"
                )
            )
        if session.azimuths_per_rev != campaign.azimuths_per_rev:
            issues.append(
                FormatIssue(
                    name,
                    "azimuths_per_rev",
                    f"{session.azimuths_per_rev} differs from campaign.json ({campaign.azimuths_per_rev})",
                )
            )
        sessions.append(SessionEntry(session, sub, rel))

    refs = [s.folder for s in sessions if s.session.role == "reference"]
    if len(refs) > 1:
        issues.append(
            FormatIssue(
                "sessions", "", f"{len(refs)} reference sessions ({', '.join(refs)}); a campaign has one"
            )
        )
    warnings: list[str] = []
    if sessions and not refs:
        warnings.append("no reference session: flap cannot be computed until one is added")
    if issues:
        raise FormatError(issues)
    assert calibration is not None
    cal_bundle = bundle.sub(cal_dir) if cal_dir else bundle
    return CampaignBundle(campaign, bundle, calibration, cal_bundle, sessions, warnings)


def _check_calibration_images_paths(images: CalibrationImages, file: str, issues: list[FormatIssue]) -> None:
    seen: dict[str, int] = {}
    for i, p in enumerate(images.pairs):
        if p.left == p.right:
            issues.append(FormatIssue(file, f"pairs[{i}]", f"left and right are the same image {p.left!r}"))
        if p.left in seen:
            issues.append(
                FormatIssue(file, f"pairs[{i}].left", f"{p.left!r} is already pairs[{seen[p.left]}]")
            )
        seen[p.left] = i


def open_session_archive(data: bytes, name: str = "session.zip") -> ZipBundle:
    """A session bundle from zip bytes; session.json at the root or in one top folder."""
    return enter_single_root(ZipBundle.open(data, name))


def write_json(path: Path | str, obj: dict[str, Any]) -> None:
    """Write ``obj`` as indented UTF-8 JSON, atomically (a temporary file renamed over)."""
    write_text(path, json.dumps(obj, indent=2) + "\n")
