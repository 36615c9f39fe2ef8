"""Text the database and the storage can keep: lengths of names and keys, no NUL, no lone
surrogate, no path clash.

The interchange formats accept any string; the platform's columns do not (``String(200)``
names and labels, ``String(500)`` keys, no NUL in PostgreSQL text or JSON, only what UTF-8
can encode: a JSON ``"\\ud800"`` escape decodes to a lone surrogate that no database takes),
and storage cannot keep both ``left/a`` and ``left/a/b.png`` as files. Uploads are checked
here, before any of their text is used (a label looked up, a name stored), so that such input
is a 422 naming the file and the field.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import PurePosixPath
from typing import Any

from backend.errors import InvalidContent, capped
from flapscope.formats import Calibration, CalibrationImages
from flapscope.formats import Campaign as CampaignSpec
from flapscope.formats import Session as SessionSpec

MAX_NAME = 200  # Campaign.name, Session.label (backend/models.py)
MAX_KEY = 500  # every storage key and stored path (backend/models.py)
_ID = "0" * 32  # the length of a row id, to measure the keys an upload will be stored under
SESSION_FILES = f"campaigns/{_ID}/sessions/{_ID}/files/"
CALIBRATION_FILES = f"campaigns/{_ID}/calibration/"


def _strings(value: Any, where: str) -> Iterator[tuple[str, str]]:
    """Every string in a JSON value, with its field path ("frames[2].left"); keys too."""
    if isinstance(value, str):
        yield where, value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield where, str(k)
            yield from _strings(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _strings(v, f"{where}[{i}]")


def _text_problem(s: str) -> str | None:
    if "\0" in s:
        return "contains a NUL character"
    try:
        s.encode("utf-8")
    except UnicodeEncodeError as exc:
        return f"contains a lone surrogate (U+{ord(s[exc.start]):04X}), which UTF-8 cannot encode"
    return None


def _nul_issues(obj: Any, where: str) -> list[str]:
    """A problem for every string in ``obj`` (keys too) that cannot be stored: NUL, lone surrogates."""
    issues = []
    for field, s in _strings(obj, ""):
        problem = _text_problem(s)
        if problem is not None:
            issues.append(f"{where}: {field or 'a key'}: {problem}")
    return issues


def check_json_text(obj: Any, where: str) -> None:
    """InvalidContent (422) if any string of a JSON value (keys too) cannot be stored."""
    _raise(where, _nul_issues(obj, where))


def _name_issue(where: str, field: str, value: str) -> list[str]:
    if len(value) > MAX_NAME:
        return [f"{where}: {field}: is {len(value)} characters long; at most {MAX_NAME}"]
    return []


def _path_issues(where: str, paths: Sequence[tuple[str, str]], prefix: str) -> list[str]:
    """Paths (field, path) too long once stored under ``prefix``, or that are a folder of another."""
    issues = []
    limit = MAX_KEY - len(prefix)
    files = {p for _f, p in paths}
    for field, path in paths:
        if len(path) > limit:
            issues.append(
                f"{where}: {field}: {path[:40]!r}... is {len(path)} characters long; at most {limit}"
            )
        clash = next((str(d) for d in PurePosixPath(path).parents if str(d) in files), None)
        if clash is not None:
            issues.append(f"{where}: {field}: {path!r} is inside {clash!r}, which is a file too")
    return issues


def _raise(where: str, issues: list[str]) -> None:
    if issues:
        raise InvalidContent(
            f"{where} cannot be kept, {len(issues)} problem(s): " + "; ".join(capped(issues, 10)),
            issues=issues,
        )


def check_session_text(spec: SessionSpec, where: str) -> None:
    """InvalidContent (422) if the session's label, text or image paths cannot be kept."""
    issues = _nul_issues(spec.to_dict(), where) + _name_issue(where, "label", spec.label)
    paths = [
        (f"frames[{i}].{side}", path)
        for i, f in enumerate(spec.frames)
        for side, path in (("left", f.left), ("right", f.right))
    ]
    issues += _path_issues(where, paths, SESSION_FILES)
    _raise(where, issues)


def check_campaign_text(
    campaign: CampaignSpec, calibration: Calibration | CalibrationImages, calibration_path: str
) -> None:
    """InvalidContent (422) if the campaign's name, its text or its calibration cannot be kept."""
    issues = _nul_issues(campaign.to_dict(), "campaign.json") + _name_issue(
        "campaign.json", "name", campaign.name
    )
    issues += _path_issues("campaign.json", [("calibration", calibration_path)], "")
    if isinstance(calibration, CalibrationImages):
        issues += _nul_issues(calibration.to_dict(), calibration_path)
        paths = [
            (f"pairs[{i}].{side}", path)
            for i, p in enumerate(calibration.pairs)
            for side, path in (("left", p.left), ("right", p.right))
        ]
        issues += _path_issues(calibration_path, paths, CALIBRATION_FILES)
    else:
        issues += _nul_issues(calibration.to_dict(), calibration_path)
    _raise("the campaign", issues)
