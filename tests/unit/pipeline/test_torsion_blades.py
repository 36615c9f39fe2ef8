"""The whole rotor and torsion together: every blade of the zoo's paper rig (small, 4 blades)
marked with the chordwise layout (an aft partner for every third marker, flapscope.synth.torsion),
through `flapscope process`, against the truth of the frames rendered.

The reference and the 4 deg (down), 1 deg cyclic state, two revolutions each at every azimuth
(support.blade_campaigns). Bounds:

- every marker of every blade, aft ones included, labelled at every azimuth (97 %, as
  test_rotor_truth) and each flap against truth/flap_blades.csv's expected flap: RMS within
  0.25 mm, every row within 1 mm (two frames' noise on the small rig; measured 0.12 to 0.14 mm
  RMS, 0.77 max). An aft marker rises with its section's pitch by chord sin(theta): 62 mm at
  4 deg is 4.3 mm, so a truth or a labelling that lost the chord offset is far outside.
- the blade comparisons within test_rotor_truth's bounds (split 0.3 mm, angles and the tip-path
  plane 0.01 deg, lag split 0.003 deg): the modes and the hub frame's origin from each blade's
  pitch-axis markers, so the aft line changes nothing (measured: splits 0.04 mm, angles
  0.0017 deg, TPP 0.0007 deg).
- torsion.csv is the measured blade's (blade 0's six stations): twist against
  truth/torsion.csv's expected twist, RMS within 0.2 deg per station (measured 0.10 to 0.13
  deg: one frame's section pitch scatters by about 0.15 deg on the small rig, two frames a
  mean), and the U95 (two revolutions, Student t) holding the truth at 75 % of the rows or
  more (measured 87 % of 102).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.blade_campaigns import REVOLUTIONS, blade_rig, rotor_truth, track_truth

from flapscope.process import process_campaign
from flapscope.synth.campaign import write_campaign
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.torsion import torsion_rig

LABEL = "750rpm-col4-down-cyc1.0"
FLAP_RMS_MM, FLAP_MAX_MM = 0.25, 1.0
SPLIT_MM, ANGLE_DEG, LAG_SPLIT_DEG = 0.3, 0.01, 0.003
TWIST_RMS_DEG, TWIST_COVERAGE = 0.2, 0.75


@dataclass(frozen=True)
class Run:
    rig: SyntheticRig
    campaign: Path
    out: Path
    spec: dict[str, Any]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    root = tmp_path_factory.mktemp("torsion-blades")
    rig = torsion_rig(blade_rig("paper", ("50rpm-col0", LABEL)))
    camp = root / "campaign"
    write_campaign(camp, preset="small", revolutions=REVOLUTIONS, seed=rig.seed, workers=2, rig=rig)
    spec = json.loads((camp / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"  # the true one: these tests are about the rotor
    (camp / "campaign.json").write_text(json.dumps(spec, indent=2))
    process_campaign(camp, root / "out", workers=2, progress=False)
    return Run(rig, camp, root / "out", spec)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_blade_s_two_lines_are_measured_with_their_flap(run: Run) -> None:
    blade_of = {m["id"]: m["blade"] for m in run.spec["markers"]}
    aft = {m["id"] for m in run.spec["markers"] if m.get("chord_mm", 0.0) != 0.0}
    n_az = run.rig.rotor.azimuths_per_rev
    assert {blade_of[i] for i in aft} == {0, 1, 2, 3} and len(aft) == 4 * 6
    for label in (run.rig.reference.label, LABEL):
        blades = _rows(run.out / label / "blades.csv")
        assert [int(b["blade"]) for b in blades] == [0, 1, 2, 3]
        assert {b["named_by"] for b in blades} == {"guide"}
        for b in blades:
            layout = sum(1 for v in blade_of.values() if v == int(b["blade"]))
            assert int(b["markers"]) == layout
            assert int(b["flap_rows"]) >= 0.97 * layout * n_az, b
    truth = {
        (int(r["azimuth_index"]), int(r["marker_id"])): float(r["flap_expected_mm"])
        for r in _rows(run.campaign / "truth" / "flap_blades.csv")
        if r["session"] == LABEL
    }
    err: dict[tuple[int, bool], list[float]] = {}
    for r in _rows(run.out / LABEL / "flap_blades.csv"):
        mid = int(r["marker_id"])
        key = (blade_of[mid], mid in aft)
        err.setdefault(key, []).append(float(r["flap_mm"]) - truth[(int(r["azimuth_index"]), mid)])
    assert sorted(err) == [(b, a) for b in range(4) for a in (False, True)]
    for key, e in err.items():
        v = np.array(e)
        rms = float(np.sqrt(np.mean(v**2)))
        print(
            f"blade {key[0]} {'aft' if key[1] else 'axis'}: flap RMS {rms:.3f} mm, max {np.abs(v).max():.3f} mm"
        )
        assert rms <= FLAP_RMS_MM and np.abs(v).max() <= FLAP_MAX_MM, key


def test_the_blades_compare_as_with_one_line(run: Run) -> None:
    rotor = json.loads((run.out / LABEL / "rotor.json").read_text())
    truth = rotor_truth(run.campaign)[LABEL]
    rows_truth = track_truth(run.campaign)
    n_az = run.rig.rotor.azimuths_per_rev
    assert [b["blade"] for b in rotor["blades"]] == [0, 1, 2, 3]
    for got, want in zip(rotor["blades"], truth["blades"], strict=True):
        split = np.mean(
            [float(rows_truth[(LABEL, j, got["blade"])]["track_expected_mm"]) for j in range(n_az)]
        )
        assert abs(got["split_mm"] - split) <= SPLIT_MM
        for k in ("cone_deg", "beta_1c_deg", "beta_1s_deg"):
            assert abs(got[k] - want["expected"][k]) <= ANGLE_DEG, (got["blade"], k)
        assert abs(got["lag_split_deg"] - want["expected"]["lag_split_deg"]) <= LAG_SPLIT_DEG
    tpp, tpp_truth = rotor["tip_path_plane"], truth["tip_path_plane"]["expected"]
    for k in ("cone_deg", "tilt_1c_deg", "tilt_1s_deg"):
        assert abs(tpp[k] - tpp_truth[k]) <= ANGLE_DEG, k


def test_torsion_is_the_measured_blade_s_against_truth(run: Run) -> None:
    rows = _rows(run.out / LABEL / "torsion.csv")
    truth = {
        (int(r["azimuth_index"]), int(r["station"])): r
        for r in _rows(run.campaign / "truth" / "torsion.csv")
        if r["session"] == LABEL
    }
    blade0 = {m["id"] for m in run.spec["markers"] if m["blade"] == 0}
    assert {r["blade"] for r in rows} == {"0"}
    assert {int(r["station"]) for r in rows} == set(range(1, 7))
    covered = []
    by_station: dict[int, list[float]] = {}
    for r in rows:
        t = truth[(int(r["azimuth_index"]), int(r["station"]))]
        assert (int(r["fore_marker_id"]), int(r["aft_marker_id"])) == (
            int(t["fore_marker_id"]),
            int(t["aft_marker_id"]),
        )
        assert {int(r["fore_marker_id"]), int(r["aft_marker_id"])} <= blade0
        e = float(r["twist_deg"]) - float(t["twist_expected_deg"])
        by_station.setdefault(int(r["station"]), []).append(e)
        if r["twist_u95_deg"]:
            covered.append(abs(e) <= float(r["twist_u95_deg"]))
    for station, e in sorted(by_station.items()):
        rms = float(np.sqrt(np.mean(np.square(e))))
        print(f"station {station}: twist RMS {rms:.3f} deg over {len(e)} azimuths")
        assert rms <= TWIST_RMS_DEG, station
    print(f"U95 holds the truth at {np.mean(covered):.0%} of {len(covered)} rows")
    assert len(covered) >= 0.9 * len(rows) and np.mean(covered) >= TWIST_COVERAGE
