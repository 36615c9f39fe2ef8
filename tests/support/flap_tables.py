"""Flap tables of the integration tests: reading flap.csv, comparing two tables, zipping a
rendered campaign or session folder for upload."""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path
from typing import Any

import pytest

KEY = ("azimuth_index", "marker_id")
INTS = ("azimuth_index", "marker_id", "n_used", "n_rejected")
# formats.md's nine, then the two docs/formats.md adds at the end.
COLUMNS = "azimuth_index,azimuth_deg,marker_id,r_mm,r_over_R,flap_mm,flap_std_mm,n_used,n_rejected,flap_u_mm,flap_u95_mm"
# Same code, same frames, same calibration: the tables agree to floating-point rounding (the
# worker sums the same numbers, maybe in another order), where flap values are tens of mm.
ABS_MM = 1e-9
REL = 1e-12


def parse_flap_csv(text: str) -> list[dict[str, Any]]:
    rows = list(csv.DictReader(io.StringIO(text)))
    return [{k: (int(v) if k in INTS else None if v == "" else float(v)) for k, v in r.items()} for r in rows]


def assert_same_table(got: list[dict[str, Any]], want: list[dict[str, Any]], what: str) -> None:
    assert got, f"{what}: empty flap table"
    g = {tuple(r[k] for k in KEY): r for r in got}
    w = {tuple(r[k] for k in KEY): r for r in want}
    assert set(g) == set(w), f"{what}: rows differ: {sorted(set(g) ^ set(w))[:5]}"
    for key, wr in w.items():
        gr = g[key]
        for col, wv in wr.items():
            if col in INTS or wv is None:
                assert gr[col] == wv, (what, key, col)
            else:
                assert gr[col] == pytest.approx(wv, rel=REL, abs=ABS_MM), (what, key, col)


def zip_rendered(root: Path, *, skip: tuple[str, ...] = ()) -> bytes:
    """A zip (stored) of every file under ``root`` but truth/ and the paths starting with ``skip``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for p in sorted(root.rglob("*")):
            rel = p.relative_to(root).as_posix()
            if p.is_file() and not rel.startswith(("truth/", *skip)):
                zf.write(p, rel)
    return buf.getvalue()
