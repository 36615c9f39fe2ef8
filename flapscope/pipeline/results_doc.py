"""docs/results.md, rendered from the table kinds and their column lists.

A test checks that docs/results.md is :func:`results_markdown`; regenerate it with
``python -m flapscope.pipeline.results_doc > docs/results.md``.
"""

from __future__ import annotations

from flapscope.pipeline.kinds import TABLE_KINDS, TableKind, table_kind

_INTRO = """\
# Result tables, column by column

<!-- Generated from the column lists in the code by `python -m flapscope.pipeline.results_doc`;
tests/unit/pipeline/test_results.py fails when this file and the code disagree. -->

`flapscope process` writes every result as a CSV table (and the JSON files the README lists);
the platform serves the same tables. Each is one kind of typed result in `flapscope`: a frozen
object with `to_dict()` (its JSON) and `from_dict()` side by side, and one table form,
`rows()` under a class-level column list (`COLUMNS`, each a `Column(name, unit,
description)`). A cell is never a list, an object or a repr of one.

**One CSV format.** Every CSV comes from `flapscope.formats.exports.csv_text(table)`, so a table
has the same bytes wherever it is made: UTF-8, `\\n` line ends, a header line of the column
names, one line a row, RFC 4180 quoting only where a text needs it; a float is Python's `repr`
of the double (the shortest text that reads back to the same double: `0.1`, `1e-05`,
`2100.0`), an int its decimal digits, a flag `true`/`false`; a missing value, NaN or an infinity
is an empty cell.

**From stored JSON.** `flapscope.pipeline.kinds.table_from_dict(kind, data)` rebuilds a table
from the `to_dict()` of its JSON kind (below), and `csv_text` of it is byte for byte the CSV
`flapscope process` writes.

Units: `mm`, `deg`, `rad`, `px`, `r/min`; `1` is a dimensionless number; `-` an identifier, a
count, a flag or a text. All lengths are mm, angles deg; azimuth psi = azimuth0_deg + i * 360 /
azimuths_per_rev in the direction of rotation; r/R the distance from the shaft axis over the tip
radius; the hub and rig frames are formats.md's.
"""


def _where(k: TableKind) -> str:
    if k.file is None:
        return "not written by `flapscope process` (the platform's)"
    scope = {
        "all": "every session",
        "measurement": "each measurement session",
        "campaign": "one per campaign",
    }[k.sessions]
    if k.layout == "torsion":
        scope += " whose layout has a torsion station (docs/formats.md, `markers[].chord_mm`)"
    return f"`OUT_DIR/{k.file}`, {scope}"


def _kind_markdown(k: TableKind) -> str:
    cls = k.cls
    json = (
        "its own `to_dict()`"
        if k.json == k.kind
        else f"the `{k.json}` kind's (`{table_kind(k.json).cls.__name__}.to_dict()`)"
    )
    if k.json_file is not None:
        json += f", written to `{k.json_file}`"
    lines = [
        f"## {k.kind}" + ("" if k.file is None else f": `{k.file.split('/')[-1]}`"),
        "",
        k.about,
        "",
        f"- File: {_where(k)}.",
        f"- Class: `{cls.__module__}.{cls.__name__}`; JSON: {json}.",
        "",
        "| column | unit | meaning |",
        "|---|---|---|",
    ]
    for c in cls.COLUMNS:
        lines.append(f"| `{c.name}` | {c.unit or '-'} | {c.description} |")
    return "\n".join(lines) + "\n"


def results_markdown() -> str:
    """docs/results.md: every table kind, its file, its JSON and its columns, from the code."""
    return _INTRO + "".join("\n" + _kind_markdown(k) for k in TABLE_KINDS)


if __name__ == "__main__":
    print(results_markdown(), end="")
