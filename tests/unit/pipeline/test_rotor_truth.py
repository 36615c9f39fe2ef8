"""The whole rotor against the synthetic truth: every blade marked, track, cone, tip-path plane.

Each rig at its small size with every blade marked and the true calibration, two revolutions
of each state (support.blade_campaigns), through `flapscope process`, against truth/rotor.json
and truth/track.csv (the `expected` values: the mean of the rendered frames, what a perfect
measurement of them gives). Bounds (issue 13): each blade's track split (rotor.json
split_mm, averaged round the disk) within 0.3 mm; each blade's cone and 1/rev flap angles
and the tip-path plane's cone and tilts within 0.01 deg (0.32 mm at 0.95 R). Single rows of
track.csv carry one azimuth's noise of two frames: RMS within 0.2 mm, every row within 0.6.
Measured (2 cores, shared): paper rig split errors 0.005-0.033 mm, cone 0.0014 deg, TPP
0.0011 deg, rows 0.07-0.11 mm RMS (0.41 max); the zoo rigs' in the printed lines (`-s`).

The rigs: ``paper`` (4 blades, 18 azimuths, so blades 1 and 3 are never at a trigger's
azimuth and are read at it through their own series; with the cyclic pair, for the
tip-path plane's cyclic deltas), ``parallel`` (3 blades, 20 azimuths, 12-bit data, parallel
axes) and ``above`` (3 blades, 24 azimuths, above the rotor looking down, 16-bit).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.blade_campaigns import rotor_truth, track_truth, write_blade_campaign

from flapscope.analysis.accuracy import flap_angle_deg
from flapscope.process import process_campaign
from flapscope.synth.rig import SyntheticRig

SPLIT_MM = 0.3
ANGLE_DEG = 0.01
ROW_RMS_MM = 0.2
ROW_MAX_MM = 0.6
LAG_SPLIT_DEG = 0.003

RIGS: dict[str, tuple[str, ...]] = {
    "paper": ("50rpm-col0", "750rpm-col4-down", "750rpm-col4-down-cyc1.0"),
    "parallel": ("50rpm-col0", "750rpm-col8"),
    "above": ("50rpm-col0", "750rpm-col8"),
}


@dataclass(frozen=True)
class Run:
    rig: SyntheticRig
    campaign: Path
    out: Path
    summary: dict[str, Any]


@pytest.fixture(scope="module")
def runs() -> dict[str, Run]:
    return {}


def _run(runs: dict[str, Run], name: str, tmp_path_factory: pytest.TempPathFactory) -> Run:
    if name not in runs:
        root = tmp_path_factory.mktemp(f"blades-{name}")
        rig = write_blade_campaign(root / "campaign", name, RIGS[name])
        summary = process_campaign(root / "campaign", root / "out", workers=2, progress=False)
        runs[name] = Run(rig, root / "campaign", root / "out", summary)
    return runs[name]


def _measured(run: Run) -> list[str]:
    return [s.label for s in run.rig.states if s.role == "measurement"]


@pytest.mark.parametrize("name", list(RIGS))
def test_track_split_cone_and_tip_path_plane_against_truth(
    runs: dict[str, Run], name: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    run = _run(runs, name, tmp_path_factory)
    truth = rotor_truth(run.campaign)
    rows_truth = track_truth(run.campaign)
    n_blades = run.rig.rotor.blade_count
    for label in _measured(run):
        rotor = json.loads((run.out / label / "rotor.json").read_text())
        t = truth[label]
        assert [b["blade"] for b in rotor["blades"]] == list(range(n_blades))
        split_err, angle_err = [], []
        for got, want in zip(rotor["blades"], t["blades"], strict=True):
            b = got["blade"]
            split_truth = np.mean(
                [
                    float(rows_truth[(label, j, b)]["track_expected_mm"])
                    for j in range(run.rig.rotor.azimuths_per_rev)
                ]
            )
            split_err.append(got["split_mm"] - split_truth)
            e = want["expected"]
            angle_err += [got[k] - e[k] for k in ("cone_deg", "beta_1c_deg", "beta_1s_deg")]
            assert abs(got["lag_split_deg"] - e["lag_split_deg"]) <= LAG_SPLIT_DEG
            # Each value has its U95 (two revolutions), and the flag says what it compares.
            assert got["cone_u95_deg"] > 0 and got["split_u95_mm"] > 0
            assert got["within_noise"] == (abs(got["split_mm"]) < got["split_u95_mm"])
        tpp, tpp_truth = rotor["tip_path_plane"], t["tip_path_plane"]["expected"]
        tpp_err = [tpp[k] - tpp_truth[k] for k in ("cone_deg", "tilt_1c_deg", "tilt_1s_deg")]
        with open(run.out / label / "track.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == n_blades * run.rig.rotor.azimuths_per_rev
        row_err = np.array(
            [
                float(r["track_mm"])
                - float(rows_truth[(label, int(r["azimuth_index"]), int(r["blade"]))]["track_expected_mm"])
                for r in rows
            ]
        )
        print(
            f"{name} {label}: split errors {np.round(split_err, 3)} mm, angles max {np.abs(angle_err).max():.4f} deg, "
            f"TPP {np.round(tpp_err, 5)} deg, rows RMS {np.sqrt(np.mean(row_err**2)):.3f} max {np.abs(row_err).max():.3f} mm"
        )
        assert np.all(np.abs(split_err) <= SPLIT_MM)
        assert np.all(np.abs(angle_err) <= ANGLE_DEG)
        assert np.all(np.abs(tpp_err) <= ANGLE_DEG)
        assert np.sqrt(np.mean(row_err**2)) <= ROW_RMS_MM and np.abs(row_err).max() <= ROW_MAX_MM


@pytest.mark.parametrize("name", list(RIGS))
def test_every_blade_named_by_its_guide_and_every_marker_measured(
    runs: dict[str, Run], name: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    run = _run(runs, name, tmp_path_factory)
    for label in [run.rig.reference.label, *_measured(run)]:
        with open(run.out / label / "blades.csv", newline="") as fh:
            blades = list(csv.DictReader(fh))
        assert [int(b["blade"]) for b in blades] == list(range(run.rig.rotor.blade_count))
        assert {b["named_by"] for b in blades} == {"guide"}
        for b in blades:
            layout = run.rig.rotor.marker_count + (1 if b["blade"] == "0" else 0)
            # Every marker of every blade at every azimuth (a marker or two under-exposed at most).
            assert int(b["flap_rows"]) >= 0.97 * layout * run.rig.rotor.azimuths_per_rev, b
        # flap.csv is blade 0's markers (its guide among them), flap_blades.csv every blade's.
        with open(run.out / label / "flap.csv", newline="") as fh:
            ids = {int(r["marker_id"]) for r in csv.DictReader(fh)}
        assert ids == {int(i) for i in run.rig.marker_ids}
    hub = json.loads((run.out / "hub_frame.json").read_text())
    true_up = run.rig.hub_to_rig[0][:, 2]
    assert math.degrees(math.acos(min(1.0, float(np.dot(hub["axis_rig"], true_up))))) < 0.05
    assert not [w for w in hub["warnings"] if "guide" in w]


def test_tip_path_plane_cyclic_deltas_and_the_papers_conversion(
    runs: dict[str, Run], tmp_path_factory: pytest.TempPathFactory
) -> None:
    run = _run(runs, "paper", tmp_path_factory)
    truth = rotor_truth(run.campaign)
    with open(run.out / "tpp.csv", newline="") as fh:
        tpp = {r["label"]: r for r in csv.DictReader(fh)}
    cyc, base = tpp["750rpm-col4-down-cyc1.0"], tpp["750rpm-col4-down"]
    assert cyc["base_label"] == "750rpm-col4-down" and base["base_label"] == ""
    want = {
        k: truth["750rpm-col4-down-cyc1.0"]["tip_path_plane"]["expected"][k]
        - truth["750rpm-col4-down"]["tip_path_plane"]["expected"][k]
        for k in ("tilt_1c_deg", "tilt_1s_deg")
    }
    # 1 deg of cyclic tilts the plane by about its 0.5 deg / deg of gain (the model's).
    assert 0.3 < float(cyc["delta_tilt_deg"]) < 0.7
    assert abs(float(cyc["delta_1c_deg"]) - want["tilt_1c_deg"]) <= ANGLE_DEG
    assert abs(float(cyc["delta_1s_deg"]) - want["tilt_1s_deg"]) <= ANGLE_DEG
    # The paper's Table 3 conversion, applied per blade: its eq. 19 over the station's lever.
    rotor = json.loads((run.out / "750rpm-col4-down" / "rotor.json").read_text())
    lever = rotor["station_r_mm"] - rotor["hinge_offset_mm"]
    for b in rotor["blades"]:
        assert b["split_angle_paper_deg"] == pytest.approx(
            math.copysign(
                float(flap_angle_deg(b["split_mm"], blade_length_mm=lever, hinge_length_mm=0.0)),
                b["split_mm"],
            )
        )
    # ... which reproduces the paper's row: 3.058 mm over L = 2100 - 150 mm is 0.090 deg.
    assert float(flap_angle_deg(3.058)) == pytest.approx(0.090, abs=5e-4)
