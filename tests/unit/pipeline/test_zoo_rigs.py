"""Every rig of the zoo (flapscope.synth.zoo) through the whole chain, against its truth.

No rig's shape may be assumed: parallel optical axes, axes crossing at the rotor, at twice
its distance with one camera toed in, or in front of it; a vertical baseline; the rig above
the rotor looking down; an oblique view; left and right swapped; 2 to 5 MP sensors (here
at their small sizes); 8, 12-in-16 and 16-bit images; cw and ccw; 18 to 36 azimuths; 3 to
5 blades; 8 to 20 markers; mild and strong distortion. Each rig's quick campaign
(support.zoo_campaigns: 8 calibration pairs, the reference at 6 azimuths and the 8 deg
state at the same 6, one revolution) is rendered once.

Calibration: from the rig's own images, ours (the stereo bundle adjustment) and OpenCV's
plain default (calibrateCamera per camera, stereoCalibrate with CALIB_USE_INTRINSIC_GUESS)
on the same images, against the true calibration, in the same run. Measured (ours; the
default agrees within 0.002 px, 0.0001 deg, 0.001 mm): focal 0.11-0.98 px, principal point
0.18-0.74 px, R 0.006-0.024 deg, T 0.32-1.75 mm. Bounds: ours no further from the truth
than the default plus 2 % of our reported sigma (both solve the same least squares on clean
corners; test_calibration_truth.py shows where they part), and focal and principal point
within 1.5 px, R 0.05 deg, T 3 mm.

Flap, processed with that calibration (its scene measured from the reference's frames),
against truth/flap.csv's flap_expected_mm: measured 0.12-0.37 mm RMS per rig (the parallel
rig's 1000 mm baseline at 5 m gives 27 mm of depth per px of disparity, the worst), with
one revolution, so per-frame noise; bound 0.6 mm. Every rendered azimuth and at least 90 %
of the layout's markers give a row, but on the oblique rig 60 %: seen 40 deg off the shaft,
at 8 deg of pitch the blade's leading edge comes within 2 px of the markers on one side of
the disk, and the detector refuses a marker with sky in the ring just outside it (its blur
would reach the centre's mask), so 2 of the 6 azimuths give no frame at all (measured 62
of 96 rows there); the shaft axis within 0.1 deg of the truth, pointing up (to the
thrust side) whichever side the cameras are on.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from support.calib_truth import RigErrors, rig_errors
from support.zoo_campaigns import truth_flap, write_quick_campaign

from flapscope.formats import Calibration, read_campaign, write_json
from flapscope.process import process_campaign
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.zoo import rig_names
from flapscope.vision.calibration import StereoCalibration, calibrate_stereo_images

FLAP_RMS_MM = 0.6
AXIS_DEG = 0.1
ROWS_SHARE = {"oblique": 0.6}  # of azimuths x markers; 0.9 for the others (see the docstring)


@dataclass(frozen=True)
class Run:
    rig: SyntheticRig
    campaign: Path
    out: Path
    ours: StereoCalibration
    default: Calibration
    summary: dict


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Run]:
    """Each rig rendered, calibrated both ways and processed on first use, then kept."""
    return {}


def _run(runs: dict[str, Run], name: str, tmp_path_factory: pytest.TempPathFactory) -> Run:
    if name in runs:
        return runs[name]
    root = tmp_path_factory.mktemp(name)
    campaign = root / "campaign"
    rig = write_quick_campaign(campaign, name)
    cb = read_campaign(campaign, check_files=False)
    ours = calibrate_stereo_images(cb.calibration, cb.calibration_bundle)  # type: ignore[arg-type]
    default = calibrate_stereo_images(
        cb.calibration,  # type: ignore[arg-type]
        cb.calibration_bundle,
        method="opencv",
        refine_intrinsics=True,
    ).calibration
    # Process with our calibration (solved once here, not again by process).
    write_json(campaign / "solved.json", ours.calibration.to_dict())
    spec = json.loads((campaign / "campaign.json").read_text())
    spec["calibration"] = "solved.json"
    (campaign / "campaign.json").write_text(json.dumps(spec))
    out = root / "out"
    summary = process_campaign(campaign, out, workers=1, progress=False)
    runs[name] = Run(rig, campaign, out, ours, default, summary)
    return runs[name]


def _sigma(result: StereoCalibration) -> np.ndarray:
    s = result.calibration.parameter_std
    return np.array(
        [
            max(s[f"{c}.{p}"] for c in ("left", "right") for p in ("fx", "fy")),
            max(float(np.hypot(s[f"{c}.cx"], s[f"{c}.cy"])) for c in ("left", "right")),
            float(np.degrees(np.linalg.norm([s[f"rvec_rad.{a}"] for a in "xyz"]))),
            float(np.linalg.norm([s[f"T.{a}"] for a in "xyz"])),
        ]
    )


def _figures(e: RigErrors) -> np.ndarray:
    return np.array([e.focal_px, e.principal_px, e.rotation_deg, e.translation_mm])


@pytest.mark.parametrize("name", rig_names())
def test_calibration_from_the_rigs_own_images(
    runs: dict[str, Run], name: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    run = _run(runs, name, tmp_path_factory)
    truth = run.rig.calibration
    ours = _figures(rig_errors(run.ours.calibration, truth))
    default = _figures(rig_errors(run.default, truth))
    print(f"{name}: ours {ours.round(4)}, OpenCV's default {default.round(4)}")
    assert np.all(ours <= default + 0.02 * _sigma(run.ours)), (ours, default)
    assert np.all(ours <= np.array([1.5, 1.5, 0.05, 3.0])), ours
    assert not run.ours.report.dropped, run.ours.report.dropped


@pytest.mark.parametrize("name", rig_names())
def test_flap_against_truth_on_every_rig(
    runs: dict[str, Run], name: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    run = _run(runs, name, tmp_path_factory)
    truth = truth_flap(run.campaign)
    (measured,) = [s for s in run.summary["sessions"] if s["role"] == "measurement"]
    assert "error" not in measured, measured.get("error")
    with open(run.out / measured["label"] / "flap.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    err = np.array(
        [
            float(r["flap_mm"]) - truth[(measured["label"], int(r["azimuth_index"]), int(r["marker_id"]))]
            for r in rows
        ]
    )
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"{name}: flap RMS error {rms:.3f} mm over {len(rows)} rows")
    assert rms <= FLAP_RMS_MM
    rendered = {int(f.azimuth_index) for f in read_campaign(run.campaign).sessions[0].session.frames}
    got = {int(r["azimuth_index"]) for r in rows}
    assert got == rendered if name not in ROWS_SHARE else got <= rendered, (got, rendered)
    assert len(rows) >= ROWS_SHARE.get(name, 0.9) * len(rendered) * run.rig.rotor.marker_count
    # The shaft axis, pointing up (to the thrust side) wherever the cameras are.
    hub = json.loads((run.out / "hub_frame.json").read_text())
    true_up = run.rig.hub_to_rig[0][:, 2]
    angle = float(np.degrees(np.arccos(np.clip(np.dot(hub["axis_rig"], true_up), -1.0, 1.0))))
    assert hub["up_from"] == "rotation" and angle < AXIS_DEG, angle
