"""Write the exports of `flapscope process` (formats.md, Exports; docs/results.md documents each).

One CSV writer for every result table (:func:`csv_text`), so that a CSV has the same
bytes wherever it is made: by `flapscope process` from a live result, or by the platform
from the result's stored ``to_dict()`` rebuilt with ``from_dict``. ``flap.csv`` has the
spec's columns, then the two it gains at the end (docs/formats.md); the other tables are
Flapscope's own.

The format, byte for byte: UTF-8, ``\\n`` line ends, a header line of the column names,
then one line a row; RFC 4180 quoting only where a text needs it (a comma, a quote, a
line break); a float is Python's ``repr`` of the double (the shortest text that reads
back to the same double: ``0.1``, ``1e-05``, ``2100.0``), an int its decimal digits, a
flag ``true``/``false``; a missing value, NaN or an infinity is an empty cell.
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

from flapscope.formats.tables import Table, check_row, column_names

#: The columns of flap.csv exactly as formats.md (Exports) gives them, in order.
FLAP_SPEC_COLUMNS: tuple[str, ...] = (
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
#: flap.csv's columns: the spec's, then the flap's standard and expanded (95 %) uncertainty,
#: added at the end as the spec allows (docs/formats.md): a reader by column name keeps working.
FLAP_COLUMNS: tuple[str, ...] = (*FLAP_SPEC_COLUMNS, "flap_u_mm", "flap_u95_mm")


def format_cell(value: Any) -> str:
    """A cell's CSV text under the one rule (module docstring)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        v = float(value)  # a numpy float64 is a float: its own repr would name the type
        return repr(v) if math.isfinite(v) else ""
    if isinstance(value, int):
        return str(int(value))
    return str(value)


def rows_csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    """CSV text with a header of ``columns`` and one line a row (a missing key is empty)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([format_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def csv_text(table: Table) -> str:
    """The CSV text of a result table: its columns, then its rows, under the one rule.

    Raises ValueError (TypeError) when a row's keys are not exactly the table's columns
    (a cell is not a scalar): a table and its documentation cannot drift apart silently.
    """
    names = column_names(table.columns())
    rows = table.rows()
    for row in rows:
        check_row(row, names, f"{type(table).__name__} ({table.KIND}.csv)")
    return rows_csv_text(names, rows)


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


def write_table(path: Path | str, table: Table) -> None:
    """Write a result table's CSV (:func:`csv_text`) atomically."""
    write_text(path, csv_text(table))


def read_csv(path: Path | str) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))
