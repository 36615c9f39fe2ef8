"""Write the exports of `flapscope process` (formats.md, Exports; the README documents each).

``flap.csv`` has exactly the spec's columns; the other tables are Flapscope's own and
are described in README.md ("Exports").
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

FLAP_COLUMNS: tuple[str, ...] = (
    "azimuth_index",
    "azimuth_deg",
    "marker_id",
    "r_mm",
    "r_over_R",
    "flap_mm",
    "flap_std_mm",
    "n_used",
    "n_rejected",
)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            return ""
        # Enough digits to round-trip a double, without trailing noise for short values.
        return repr(value)
    return str(value)


def csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    """CSV text with a header of ``columns`` and one line a row (missing keys are empty)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def write_text(path: Path | str, text: str) -> None:
    """Write UTF-8 text atomically (a temporary file renamed over the target)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_csv(path: Path | str, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    write_text(path, csv_text(columns, rows))


def write_flap_csv(path: Path | str, rows: Iterable[Mapping[str, Any]]) -> None:
    """``flap.csv`` with exactly formats.md's columns, one row per azimuth and marker."""
    write_csv(path, FLAP_COLUMNS, rows)


def read_csv(path: Path | str) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))
