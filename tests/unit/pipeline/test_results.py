"""The typed result contract: every kind round-trips through its JSON, has flat rows of exactly its
columns, and writes the same CSV bytes from live and from stored results; docs/results.md is the
column lists'.

Real results: the `small` campaign of conftest.py (with its bad frames) measured with its true
calibration; n_boot 10 so that the modes carry bootstrap scatters, as `flapscope process`'s do.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from scipy import stats

from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.analysis.modes import ModeSet
from flapscope.analysis.tpp import TppCampaign
from flapscope.formats import parse_calibration, read_campaign
from flapscope.formats.exports import FLAP_COLUMNS, csv_text, format_cell
from flapscope.formats.tables import Column, FixedColumns, Row, Table
from flapscope.pipeline import (
    ReferenceResult,
    RunSummary,
    SessionResult,
    cyclic_deltas,
    reference_result,
    session_result,
    session_summary,
    tip_path_planes,
)
from flapscope.pipeline.kinds import TABLE_KINDS, table_from_dict, table_kind
from flapscope.pipeline.results_doc import results_markdown
from flapscope.rotor.flap import FlapResult, FlapSamples, FlapTable, ReferenceHeights
from flapscope.rotor.leadlag import LeadLagTable

ROOT = Path(__file__).resolve().parents[3]
UNITS = {"mm", "deg", "rad", "px", "r/min", "1", ""}
SCALARS = (type(None), bool, int, float, str)


@dataclass(frozen=True)
class Live:
    reference: ReferenceResult
    results: dict[str, SessionResult]
    cyclic: CyclicResults
    run: RunSummary
    tpp: TppCampaign


@pytest.fixture(scope="module")
def live(small_campaign: Path) -> Live:
    from flapscope.pipeline import Measurer
    from flapscope.process import _init_worker, campaign_scene, measure_session

    cb = read_campaign(small_campaign, check_files=False)
    calibration = parse_calibration(
        json.loads((small_campaign / "calibration.json").read_text()), "calibration.json"
    )
    scene = campaign_scene(cb, calibration)
    _init_worker(str(small_campaign), calibration.to_dict(), cb.campaign.to_dict(), scene.to_dict())
    rig = Measurer(cb.campaign, calibration, scene).rig
    ref = cb.reference
    assert ref is not None
    frames, skipped = measure_session(ref, None, progress=False)
    reference = reference_result(cb.campaign, ref.session, frames, rig=rig)
    summaries = [session_summary(ref.session, reference, frames_used=len(frames), skipped=skipped)]
    results: dict[str, SessionResult] = {}
    for label in ("750rpm-col4-down", "750rpm-col4-down-cyc1.0", "750rpm-col8"):
        entry = cb.session(label)
        frames, skipped = measure_session(entry, None, progress=False)
        results[label] = session_result(cb.campaign, entry.session, frames, reference, rig=rig, n_boot=10)
        summaries.append(
            session_summary(entry.session, results[label], frames_used=len(frames), skipped=skipped)
        )
    failed = cb.session("750rpm-col0").session
    summaries.append(
        session_summary(failed, None, frames_used=0, error="session '750rpm-col0': no usable frame")
    )
    sessions = [(cb.session(label).session, r) for label, r in results.items()]
    cyc = cyclic_deltas(cb.campaign, sessions)
    tpp = tip_path_planes(sessions)
    run = RunSummary(
        campaign=cb.campaign.name,
        out="out",
        solved_from_images=False,
        calibration_report=None,
        scene=scene.to_dict(),
        sessions=tuple(summaries),
        cyclic=cyc,
        workers=1,
        wall_s=1.5,
    )
    return Live(reference, results, cyc, run, tpp)


def every_table(live: Live) -> list[tuple[str, Table]]:
    """(where, table) for every kind, from the reference, the measurement sessions and the campaign."""
    out: list[tuple[str, Table]] = [(f"reference {k}", t) for k, t in live.reference.tables().items()]
    for label, r in live.results.items():
        out += [(f"{label} {k}", t) for k, t in r.tables().items()]
    c = live.cyclic
    out += [
        ("hub", live.reference.hub),
        ("cyclic", c),
        ("cyclic fits", c.fits()),
        ("cyclic marker fits", c.marker_fits()),
        ("cyclic marker deltas", c.marker_deltas()),
        ("tpp", live.tpp),
        ("run", live.run),
        *((f"summary {s.label}", s) for s in live.run.sessions),
    ]
    return out


def test_every_kind_is_among_the_tables(live: Live) -> None:
    kinds = {t.KIND for _, t in every_table(live)}
    # The small preset's layout has one line of markers: no kind that needs a chordwise one
    # (tests/unit/pipeline/test_torsion_pipeline.py has those).
    assert kinds == {k.kind for k in TABLE_KINDS if k.layout is None}
    for k in TABLE_KINDS:
        assert k.kind == k.cls.KIND and table_kind(k.json).json == k.json


def _json(x: Any) -> str:
    return json.dumps(x, sort_keys=False)


def test_every_kind_round_trips_through_its_json(live: Live) -> None:
    for where, table in every_table(live):
        stored = json.loads(_json(table.to_dict()))  # as the platform keeps it
        back = type(table).from_dict(stored)
        assert type(back) is type(table), where
        assert _json(back.to_dict()) == _json(table.to_dict()), where
        assert back.rows() == table.rows(), where
        assert csv_text(back) == csv_text(table), where
        # The kind's JSON kind rebuilds it too (a view shares its data's JSON).
        assert csv_text(table_from_dict(table.KIND, stored)) == csv_text(table), where


def test_rows_have_exactly_their_columns_and_flat_cells(live: Live) -> None:
    for where, table in every_table(live):
        names = tuple(c.name for c in table.columns())
        assert len(set(names)) == len(names), where
        rows = table.rows()
        for row in rows:
            assert tuple(row) == names, where
            for name, value in row.items():
                assert type(value) in SCALARS, f"{where}: {name} is a {type(value).__name__}"
        text = csv_text(table)
        lines = text.split("\n")
        assert lines[0] == ",".join(names) and lines[-1] == "" and len(lines) == len(rows) + 2, where
        assert "[" not in text and "{" not in text, where


def test_the_tables_have_rows(live: Live) -> None:
    """Every kind has rows on this campaign (so that the checks above check something)."""
    for where, table in every_table(live):
        if table.KIND == "leadlag" and not table.rows():
            continue
        assert table.rows(), where


def test_columns_carry_a_unit_and_one_line_of_meaning() -> None:
    for k in TABLE_KINDS:
        for c in k.cls.COLUMNS:
            assert c.name and c.name == c.name.strip() and "," not in c.name, (k.kind, c)
            assert c.unit in UNITS, (k.kind, c)
            assert c.description and "\n" not in c.description and "|" not in c.description, (k.kind, c)


def test_mode_columns_follow_the_order(live: Live) -> None:
    modes = live.results["750rpm-col4-down"].modes
    assert modes.order == 4
    names = [c.name for c in modes.columns()]
    assert names[:13] == [
        "azimuth_index", "azimuth_deg", "order",
        "a0_mm", "a1_mm", "a2_mm", "a3_mm", "a4_mm",
        "a0_std_mm", "a1_std_mm", "a2_std_mm", "a3_std_mm", "a4_std_mm",
    ]  # fmt: skip
    assert names[13:24] == [
        "hinge_r_over_R", "rms_mm", "n_markers", "cond",
        "a0_se_mm", "a1_se_mm", "a2_se_mm", "a3_se_mm", "a4_se_mm", "dof", "n_boot",
    ]  # fmt: skip
    # Appended after them: each coefficient's U95, then the flap and its U95 at the stations.
    assert names[24:] == [
        "a0_u95_mm", "a1_u95_mm", "a2_u95_mm", "a3_u95_mm", "a4_u95_mm",
        "flap_r30_mm", "flap_r50_mm", "flap_r70_mm", "flap_r90_mm",
        "flap_r30_u95_mm", "flap_r50_u95_mm", "flap_r70_u95_mm", "flap_r90_u95_mm",
    ]  # fmt: skip
    row = modes.rows()[0]
    assert row["a4_std_mm"] is not None and row["n_boot"] == 10
    fit = modes.fits[0]
    assert row["flap_r70_mm"] == pytest.approx(float(fit.evaluate(0.7)), abs=1e-12)
    assert row["flap_r70_u95_mm"] is not None and row["flap_r70_u95_mm"] > 0.0
    # A set stored before it said its order takes its fits'.
    legacy = {k: v for k, v in modes.to_dict().items() if k != "order"}
    assert ModeSet.from_dict(legacy).order == 4
    assert ModeSet.from_dict({"fits": [], "failures": []}).columns() == ModeSet((), {}).columns()


def test_flap_csv_is_formats_md_nine_columns_then_the_uncertainty(live: Live) -> None:
    spec = "azimuth_index,azimuth_deg,marker_id,r_mm,r_over_R,flap_mm,flap_std_mm,n_used,n_rejected"
    header = spec + ",flap_u_mm,flap_u95_mm"  # CSVs grow only at their end (docs/formats.md)
    assert ",".join(FLAP_COLUMNS) == header
    formats_md = ROOT.parent / "shared" / "spec" / "formats.md"
    if formats_md.is_file():
        assert spec in formats_md.read_text()
    assert header in (ROOT / "docs" / "formats.md").read_text()
    for table in (live.reference.flap_table, *(r.flap_table for r in live.results.values())):
        assert csv_text(table).split("\n")[0] == header
        assert tuple(c.name for c in table.columns()) == FLAP_COLUMNS
    full = live.results["750rpm-col8"].flap_table.full()
    names = [c.name for c in full.columns()]
    # flap_full.csv: formats.md's nine and the standard errors as before, then the budget.
    assert names[:11] == [*spec.split(","), "flap_se_mm", "flap_se_prop_mm"]
    assert names[11:13] == ["flap_u_mm", "flap_u95_mm"] and "flap_angle_u95_deg" in names[13:]


def test_flap_csv_bytes_follow_the_one_rule() -> None:
    """flap.csv's bytes, exactly: repr floats, decimal ints, LF, no trailing zeros invented."""
    t = FlapTable(
        azimuth_index=np.array([0, 1]),
        azimuth_deg=np.array([0.0, 20.0]),
        marker_id=np.array([1, 1]),
        r_mm=np.array([600.0, 600.0]),
        r_over_R=np.array([600.0, 600.0]) / 2100.0,
        flap_mm=np.array([1.5, -0.1]),
        flap_std_mm=np.array([0.0, 1e-05]),
        n_used=np.array([2, 3]),
        n_rejected=np.array([0, 1]),
        flap_se_mm=np.array([0.0, 0.1]),
        flap_se_prop_mm=None,
        tip_radius_mm=2100.0,
    )
    # Without errors the uncertainty falls back on flap_se_mm with n_used - 1 dof: U95 = t(2) 0.1.
    text = csv_text(t)
    head, last = text.rsplit(",", 1)
    assert head == (
        "azimuth_index,azimuth_deg,marker_id,r_mm,r_over_R,flap_mm,flap_std_mm,n_used,n_rejected,"
        "flap_u_mm,flap_u95_mm\n"
        "0,0.0,1,600.0,0.2857142857142857,1.5,0.0,2,0,0.0,0.0\n"
        "1,20.0,1,600.0,0.2857142857142857,-0.1,1e-05,3,1,0.1"
    )
    assert last.endswith("\n") and float(last) == pytest.approx(float(stats.t.ppf(0.975, 2)) * 0.1, rel=1e-12)
    assert (
        csv_text(t.full())
        .split("\n")[1]
        .startswith("0,0.0,1,600.0,0.2857142857142857,1.5,0.0,2,0,0.0,,0.0,0.0")
    )


def test_the_cell_rule() -> None:
    assert format_cell(np.float64(0.1)) == "0.1" and format_cell(0.1 + 0.2) == "0.30000000000000004"
    assert format_cell(float("nan")) == "" and format_cell(float("inf")) == "" and format_cell(None) == ""
    assert format_cell(True) == "true" and format_cell(3) == "3" and format_cell("a,b") == "a,b"


def test_csv_text_refuses_rows_that_are_not_its_columns() -> None:
    @dataclass(frozen=True)
    class Bad(FixedColumns):
        KIND: ClassVar[str] = "bad"
        COLUMNS: ClassVar[tuple[Column, ...]] = (Column("a", "", "a"),)
        row: Any

        def rows(self) -> list[Row]:
            return [self.row]

        def to_dict(self) -> dict[str, Any]:
            return {}

        @classmethod
        def from_dict(cls, data: Any) -> Bad:
            return cls({})

    assert csv_text(Bad({"a": 1})) == "a\n1\n"
    with pytest.raises(ValueError, match="extra"):
        csv_text(Bad({"a": 1, "b": 2}))
    with pytest.raises(ValueError, match="missing"):
        csv_text(Bad({}))
    with pytest.raises(TypeError, match="list"):
        csv_text(Bad({"a": [1, 2]}))
    with pytest.raises(TypeError, match="int64"):
        csv_text(Bad({"a": np.int64(1)}))


def test_the_parts_round_trip(live: Live) -> None:
    """The objects inside the kinds: flap result and samples, reference heights, lead-lag, reference."""
    r = live.results["750rpm-col4-down"]
    assert _json(FlapResult.from_dict(json.loads(_json(r.flap.to_dict()))).to_dict()) == _json(
        r.flap.to_dict()
    )
    s = FlapSamples.from_dict(r.flap.samples.to_dict())
    assert np.array_equal(s.used, r.flap.samples.used) and s.used.dtype == np.bool_
    h = live.reference.heights
    assert _json(ReferenceHeights.from_dict(json.loads(_json(h.to_dict()))).to_dict()) == _json(h.to_dict())
    assert r.leadlag is not None
    assert _json(LeadLagTable.from_dict(json.loads(_json(r.leadlag.to_dict()))).to_dict()) == _json(
        r.leadlag.to_dict()
    )
    ref = live.reference
    back = ReferenceResult.from_dict(json.loads(_json(ref.to_dict())))
    assert _json(back.to_dict()) == _json(ref.to_dict())
    assert csv_text(back.flap_table) == csv_text(ref.flap_table)
    # ReferenceResult stores its points' covariances as their upper triangles (PointTable.to_rows),
    # and a live covariance is symmetric only to rounding: sigma_z_mm may move in its last digits.
    live_rows, back_rows = ref.points.rows(), back.points.rows()
    assert [{**r, "sigma_z_mm": None} for r in back_rows] == [{**r, "sigma_z_mm": None} for r in live_rows]
    a = np.array([r["sigma_z_mm"] for r in back_rows], dtype=float)
    b = np.array([r["sigma_z_mm"] for r in live_rows], dtype=float)
    assert np.allclose(a, b, rtol=1e-12, atol=0.0)


def test_the_summaries_are_the_run_summary_entries(live: Live) -> None:
    """Each result's own summary is its entry of the run summary, less what only process knows."""
    ref = live.reference
    assert all(r["flap_mm"] == 0.0 for r in ref.flap_table.rows())
    for label, r in live.results.items():
        entry = next(s for s in live.run.sessions if s.label == label).to_dict()
        assert {k: entry[k] for k in r.summary()} == r.summary()
    entry = next(s for s in live.run.sessions if s.role == "reference").to_dict()
    assert {k: entry[k] for k in ref.summary()} == ref.summary()


def test_cyclic_deltas_from_stored_flap_tables_are_the_live_ones(live: Live, small_campaign: Path) -> None:
    cb = read_campaign(small_campaign, check_files=False)
    pairs = [(cb.session(label).session, r) for label, r in live.results.items()]
    stored = [(s, FlapTable.from_dict(json.loads(_json(r.flap.table.to_dict())))) for s, r in pairs]
    assert cyclic_deltas(cb.campaign, pairs).to_dict() == live.cyclic.to_dict()
    assert cyclic_deltas(cb.campaign, stored).to_dict() == live.cyclic.to_dict()
    c = live.cyclic.results
    assert [r.label for r in c] == ["750rpm-col4-down-cyc1.0"] and c[0].fit is not None
    rows = live.cyclic.rows()
    assert len(rows) == 18 and all(row["amplitude_mm"] == c[0].fit.amplitude_mm for row in rows)
    assert len(live.cyclic.marker_fits().rows()) == len(c[0].per_marker) > 10


def test_an_unpaired_or_failed_cyclic_session_is_a_row_with_its_reason() -> None:
    data = {
        "cyclic": [
            {
                "label": "c2",
                "base_label": None,
                "failure": "no 0-cyclic session at 750 r/min",
                "deltas": [],
                "fit": None,
            }
        ]
    }
    c = CyclicResults.from_dict(data)
    assert c.to_dict() == data and c.rows() == []
    assert c.fits().rows() == [
        {
            "label": "c2", "base_label": None, "cyclic_deg": None, "r_over_R": None,
            "amplitude_mm": None, "phase_deg": None, "offset_mm": None, "rms_mm": None,
            "amplitude_se_mm": None, "phase_se_deg": None, "offset_se_mm": None, "n_points": None, "dof": None,
            "failure": "no 0-cyclic session at 750 r/min",
            "amplitude_u95_mm": None, "phase_u95_deg": None, "offset_u95_mm": None, "noise_floor_mm": None,
            "significant": None,
        }
    ]  # fmt: skip


def test_the_summary_table_counts_what_summary_json_lists(live: Live) -> None:
    rows = {r["label"]: r for r in live.run.rows()}
    col8 = rows["750rpm-col8"]
    assert col8["frames_skipped"] == 2 and col8["frames_used"] == col8["frames_total"] - 2
    assert col8["flap_min_mm"] is not None and math.isfinite(float(col8["flap_min_mm"]))
    assert rows["50rpm-col0"]["role"] == "reference" and rows["50rpm-col0"]["flap_min_mm"] is None
    failed = rows["750rpm-col0"]
    assert failed["error"] and failed["points"] is None
    d = next(s for s in live.run.sessions if s.label == "750rpm-col0").to_dict()
    assert list(d)[-1] == "error" and "frames_measured" not in d


def test_docs_results_md_is_the_column_lists() -> None:
    doc = ROOT / "docs" / "results.md"
    assert doc.read_text() == results_markdown(), (
        "docs/results.md is out of date: python -m flapscope.pipeline.results_doc > docs/results.md"
    )
    for k in TABLE_KINDS:
        for c in k.cls.COLUMNS:
            assert f"| `{c.name}` |" in doc.read_text()
    readme = (ROOT / "README.md").read_text()
    assert "docs/results.md" in readme
