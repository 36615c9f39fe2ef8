"""`flapscope process` end to end on the `small` synthetic campaign, calibrated from its images.

The campaign (5 states, 2 revolutions, 1024 x 1024) is rendered once for the module. Its
truth gives, per session, azimuth and marker, ``flap_expected_mm``: the mean over the
rendered frames of the true flap (so the per-revolution scatter the rig puts in is not
counted as measurement error). Tolerances:

- flap RMS error <= 0.5 mm per session (the issue's bound; the target is 0.25 mm, and the
  figure is printed): with f = 1113 px and B = 2 m, depth moves 11 mm per px of
  disparity, so 0.02 px centres give ~0.3 mm per frame, ~0.2 mm over 2 revolutions;
- shaft axis within 0.1 deg (2 revolutions of a reference run; the rotor unit tests check
  0.02 deg at 10 revolutions), origin height within 1 mm along the axis.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flapscope.cli import main
from flapscope.formats import read_campaign
from flapscope.formats.exports import FLAP_COLUMNS, csv_text, read_csv
from flapscope.pipeline import ProcessingError, ReferenceResult, cyclic_deltas, session_result
from flapscope.pipeline.kinds import TABLE_KINDS, table_from_dict
from flapscope.process import process_campaign
from flapscope.rotor.flap import FlapTable

FLAP_RMS_BOUND_MM = 0.5


@pytest.fixture(scope="module")
def campaign(small_campaign: Path) -> Path:
    """The `small` campaign of conftest.py, with its bad and its missing image."""
    return small_campaign


@pytest.fixture(scope="module")
def processed(campaign: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("out")
    summary = process_campaign(campaign, out, workers=2, progress=False)
    return out, summary


def _truth(campaign: Path) -> dict[tuple[str, int, int], float]:
    with open(campaign / "truth/flap.csv", newline="") as fh:
        return {
            (r["session"], int(r["azimuth_index"]), int(r["marker_id"])): float(r["flap_expected_mm"])
            for r in csv.DictReader(fh)
        }


def test_flap_against_truth_is_within_half_a_millimetre(
    campaign: Path, processed: tuple[Path, dict[str, Any]]
) -> None:
    out, summary = processed
    truth = _truth(campaign)
    figures: dict[str, float] = {}
    for s in summary["sessions"]:
        if s["role"] != "measurement":
            continue
        rows = read_csv(out / s["label"] / "flap.csv")
        err = np.array(
            [
                float(r["flap_mm"]) - truth[(s["label"], int(r["azimuth_index"]), int(r["marker_id"]))]
                for r in rows
            ]
        )
        assert err.size >= 0.9 * 18 * 17, f"{s['label']}: only {err.size} azimuth-marker rows"
        figures[s["label"]] = float(np.sqrt(np.mean(err**2)))
    print("flap RMS error against truth (mm):", json.dumps(figures))
    assert len(figures) == 4
    for label, rms in figures.items():
        assert rms <= FLAP_RMS_BOUND_MM, f"{label}: flap RMS error {rms:.3f} mm > {FLAP_RMS_BOUND_MM} mm"


def test_flap_csv_has_exactly_the_spec_columns(processed: tuple[Path, dict[str, Any]]) -> None:
    out, summary = processed
    for s in summary["sessions"]:
        header = (out / s["label"] / "flap.csv").read_text().splitlines()[0]
        assert tuple(header.split(",")) == FLAP_COLUMNS


def test_every_export_is_written(processed: tuple[Path, dict[str, Any]]) -> None:
    out, summary = processed
    for name in (
        "summary.json",
        "hub_frame.json",
        "cyclic.csv",
        "cyclic.json",
        "calibration.json",
        "calibration-report.json",
        "scene.json",
    ):
        assert (out / name).is_file(), name
    for k in TABLE_KINDS:
        if k.file is not None and k.sessions == "campaign":
            assert (out / k.file).is_file(), k.file
    for s in summary["sessions"]:
        files = {"flap.csv", "points.csv"} | (
            {"modes.csv", "laws.json", "leadlag.csv"} if s["role"] == "measurement" else set()
        )
        files |= {
            k.file.split("/")[1]
            for k in TABLE_KINDS
            if k.file is not None
            and k.file.startswith("<label>/")
            and (k.sessions == "all" or s["role"] == "measurement")
            and k.layout is None  # the small preset's layout has one line of markers: no torsion
        }
        assert not (out / s["label"] / "torsion.csv").exists()
        for f in files:
            assert (out / s["label"] / f).is_file(), f"{s['label']}/{f}"
    modes = read_csv(out / "750rpm-col4-down" / "modes.csv")
    assert len(modes) == 18
    # The constraint: the fitted mode passes through zero flap at the hinge.
    for m in modes:
        x = float(m["hinge_r_over_R"])
        h = sum(float(m[f"a{k}_mm"]) * x**k for k in range(int(m["order"]) + 1))
        assert abs(h) < 1e-9


def test_bad_frame_is_reported_and_skipped(processed: tuple[Path, dict[str, Any]]) -> None:
    _, summary = processed
    s = next(s for s in summary["sessions"] if s["label"] == "750rpm-col8")
    reasons = sorted(k["reason"] for k in s["frames_skipped"])
    assert len(reasons) == 2, reasons
    assert all(r.startswith("unreadable: ") for r in reasons)
    assert any(r.endswith("is not in the bundle") for r in reasons)
    assert any("cannot be decoded" in r for r in reasons)
    assert s["frames_used"] == s["frames_total"] - 2


def _hub_errors(hub: dict[str, Any], campaign: Path) -> tuple[float, float, float]:
    """(axis angle deg, origin height mm along the axis, origin offset mm across it) vs truth."""
    rig = json.loads((campaign / "truth/rig.json").read_text())
    r_true = np.array(rig["hub_to_rig"]["R"])
    d = np.array(hub["origin_rig_mm"]) - np.array(rig["hub_to_rig"]["t_mm"])
    angle = float(np.degrees(np.arccos(np.clip(np.array(hub["axis_rig"]) @ r_true[:, 2], -1.0, 1.0))))
    return angle, float(d @ r_true[:, 2]), float(np.linalg.norm(d @ r_true[:, :2]))


def test_hub_frame_with_the_solved_calibration(
    campaign: Path, processed: tuple[Path, dict[str, Any]]
) -> None:
    """With a calibration solved from 12 chessboard views the rig frame itself is known to
    ~0.03 deg and a few mm (its principal point to ~0.5 px is 0.5/1113 rad): the hub frame
    can be no closer to the true one than that, while flap (a difference) is unaffected."""
    out, _ = processed
    angle, dz, dxy = _hub_errors(json.loads((out / "hub_frame.json").read_text()), campaign)
    print(f"solved calibration: axis {angle:.4f} deg, origin height {dz:+.2f} mm, across {dxy:.2f} mm")
    assert angle < 0.1
    assert abs(dz) < 3.0 and dxy < 10.0


def test_reference_result_round_trips_and_recovers_the_hub(campaign: Path) -> None:
    """With the true calibration the image chain recovers the shaft axis within 0.02 deg and
    the origin within 0.5 mm (the issue's figures) from 2 revolutions of the reference; and
    flap computed against the reference stored as JSON equals flap against the live one."""
    from flapscope.formats import parse_calibration
    from flapscope.pipeline import Measurer, reference_result
    from flapscope.process import _init_worker, campaign_scene, measure_session

    cb = read_campaign(campaign, check_files=False)  # one image is missing on purpose
    calibration = parse_calibration(
        json.loads((campaign / "calibration.json").read_text()), "calibration.json"
    )
    scene = campaign_scene(cb, calibration)
    _init_worker(str(campaign), calibration.to_dict(), cb.campaign.to_dict(), scene.to_dict())
    rig = Measurer(cb.campaign, calibration, scene).rig
    ref = cb.reference
    assert ref is not None
    frames, _ = measure_session(ref, None, progress=False)
    reference = reference_result(cb.campaign, ref.session, frames, rig=rig)
    angle, dz, dxy = _hub_errors(reference.hub.to_dict(), campaign)
    print(f"true calibration: axis {angle:.4f} deg, origin height {dz:+.3f} mm, across {dxy:.3f} mm")
    assert angle < 0.02
    assert abs(dz) < 0.5 and dxy < 0.5
    stored = ReferenceResult.from_dict(json.loads(json.dumps(reference.to_dict())))
    entry = cb.session("750rpm-col4-down")
    mframes, _ = measure_session(entry, None, progress=False)
    a = session_result(cb.campaign, entry.session, mframes, reference, rig=rig, n_boot=0)
    b = session_result(cb.campaign, entry.session, mframes, stored, rig=rig, n_boot=0)
    assert list(a.flap.table.rows()) == list(b.flap.table.rows())
    # Cyclic deltas from results stored as JSON (as the platform keeps them) equal the live ones.
    cyc = cb.session("750rpm-col4-down-cyc1.0")
    cframes, _ = measure_session(cyc, None, progress=False)
    c = session_result(cb.campaign, cyc.session, cframes, reference, rig=rig, n_boot=0)
    live = cyclic_deltas(cb.campaign, [(entry.session, a), (cyc.session, c)]).to_dict()["cyclic"]
    stored_results = [
        (entry.session, FlapTable.from_dict(json.loads(json.dumps(a.flap.table.to_dict())))),
        (cyc.session, FlapTable.from_dict(json.loads(json.dumps(c.flap.table.to_dict())))),
    ]
    assert cyclic_deltas(cb.campaign, stored_results).to_dict()["cyclic"] == live
    assert live[0]["fit"]["amplitude_mm"] > 5.0


def test_cyclic_delta_is_fitted(processed: tuple[Path, dict[str, Any]]) -> None:
    out, _ = processed
    cyclic = json.loads((out / "cyclic.json").read_text())["cyclic"]
    assert [c["label"] for c in cyclic] == ["750rpm-col4-down-cyc1.0"]
    c = cyclic[0]
    assert c["base_label"] == "750rpm-col4-down"
    assert len(c["deltas"]) == 18
    # 1 deg of cyclic gives a clear 1/rev delta; its fit follows the deltas closely.
    assert c["fit"]["amplitude_mm"] > 5.0
    assert c["fit"]["rms_mm"] < 0.2 * c["fit"]["amplitude_mm"]


def test_validate_refuses_the_campaign_with_the_missing_image(
    campaign: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["validate", str(campaign)]) == 1
    assert (
        "sessions/750rpm-col8/session.json: frames[9].right: 'right/r0000_a09.png' is not in the bundle"
        in (capsys.readouterr().err)
    )


def test_campaign_without_reference_says_why(campaign: Path, tmp_path: Path) -> None:
    copy = tmp_path / "noref"
    shutil.copytree(campaign, copy, ignore=shutil.ignore_patterns("50rpm-col0"))
    with pytest.raises(ProcessingError, match="no reference session"):
        process_campaign(copy, tmp_path / "out", workers=1, progress=False)


def test_process_command_exits_1_with_the_reason(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "noref"
    shutil.copytree(campaign, copy, ignore=shutil.ignore_patterns("50rpm-col0"))
    assert main(["process", str(copy), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    assert "has no reference session" in capsys.readouterr().err


def test_every_csv_with_a_json_file_is_its_table_rebuilt_from_that_json(
    processed: tuple[Path, dict[str, Any]],
) -> None:
    """The platform's contract: a table rebuilt from its stored JSON (``from_dict``) gives, through
    ``csv_text``, the very bytes `flapscope process` wrote."""
    out, summary = processed
    measured = [s["label"] for s in summary["sessions"] if s["role"] == "measurement" and "error" not in s]
    checked = 0
    for k in TABLE_KINDS:
        if k.file is None or k.json_file is None or k.layout is not None:
            continue
        for label in measured if "<label>" in k.file else [""]:
            data = json.loads((out / k.json_file.replace("<label>", label)).read_text())
            written = (out / k.file.replace("<label>", label)).read_bytes()
            assert csv_text(table_from_dict(k.kind, data)).encode("utf-8") == written, k.file.replace(
                "<label>", label
            )
            checked += 1
    # laws.json: 4 kinds; rotor.json: rotor, track, track_harmonics; the campaign's 6 and tpp.json's.
    assert checked == (4 + 3) * len(measured) + 6 + 1
