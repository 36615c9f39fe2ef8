"""`flapscope doctor`: the rig's geometry and the first reference frames, against the rig's truth.

A campaign of the ``small`` rig with its reference session only (1 revolution, the true
calibration) is rendered once. Its truth: baseline 2000 mm, both cameras toed in by
11.3 deg so that the optical axes cross at the hub, 5000 mm away (the right camera's
mounting errors of 0.35/0.25 deg make them pass a few tens of mm apart), markers about
10 px across, depth resolution Z^2 / (f B) = 11.2 mm per px of disparity.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flapscope.cli import main
from flapscope.doctor import rig_geometry
from flapscope.synth.campaign import write_campaign
from flapscope.synth.config import preset
from flapscope.synth.rig import SyntheticRig


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = preset("small")
    rig = SyntheticRig(
        replace(p.rig, calibration_pairs=1),
        p.rotor,
        p.flap,
        p.states[:1],
        seed=5,
        name="doctor",
        options=replace(p.options, revolutions=1),
    )
    out = tmp_path_factory.mktemp("doctor") / "campaign"
    write_campaign(out, preset="small", revolutions=1, seed=5, workers=2, rig=rig)
    spec = json.loads((out / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    (out / "campaign.json").write_text(json.dumps(spec))
    return out


def _doctor(folder: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, dict]:
    code = main(["doctor", str(folder), "--json", *extra])
    return code, json.loads(capsys.readouterr().out)


def test_the_rig_geometry_is_the_true_one() -> None:
    rig = SyntheticRig.from_preset("small")
    g = rig_geometry(rig.calibration)
    assert g.baseline_mm == pytest.approx(2000.0, abs=1e-6)
    assert g.axes_angle_deg == pytest.approx(2 * 11.31, abs=0.5)  # toe-in plus mounting errors
    assert g.crossing_mm is not None and g.crossing_mm == pytest.approx(5000.0, rel=0.05)
    assert g.baseline_axis == "horizontal" and g.right_side == "+x"


def test_a_good_campaign_passes_with_its_figures(campaign: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, d = _doctor(campaign, capsys)
    assert code == 0 and d["ok"], d["findings"]
    assert d["geometry"]["baseline_mm"] == pytest.approx(2000.0, abs=0.01)
    # Depth resolution at the rotor: Z^2 / (f B) with Z = 5 m, f = 1113 px, B = 2 m (the
    # rectified focal length differs from the cameras' by under 2 %).
    assert d["resolution"]["depth_per_px_mm"] == pytest.approx(5000.0**2 / (1113.0 * 2000.0), rel=0.05)
    assert 4800.0 < d["resolution"]["depth_mm"] < 5200.0
    # Every probed frame matched (nearly) every one of the blade's 17 markers.
    assert len(d["frames"]) == 8
    assert all(f["error"] is None and f["pairs"] >= 15 for f in d["frames"]), d["frames"]
    lo, hi = d["scene"]["marker_px"]
    assert lo < 9.5 and hi > 10.5


def test_without_a_reference_it_says_what_is_missing(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "c"
    shutil.copytree(campaign, folder)
    path = folder / "sessions/50rpm-col0/session.json"
    spec = json.loads(path.read_text())
    spec["role"] = "measurement"
    path.write_text(json.dumps(spec))
    code, d = _doctor(folder, capsys)
    assert code == 1 and not d["ok"]
    assert any(f["severity"] == "error" and "no reference session" in f["what"] for f in d["findings"])


def test_a_calibration_of_another_rig_is_named(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A calibration for 2048 x 2048 images against 1024 x 1024 frames: an error naming both sizes."""
    folder = tmp_path / "c"
    shutil.copytree(campaign, folder)
    cal = json.loads((folder / "calibration.json").read_text())
    cal["image_size"] = [2048, 2048]
    (folder / "calibration.json").write_text(json.dumps(cal))
    code, d = _doctor(folder, capsys, "--frames", "2")
    assert code == 1
    errors = [f["what"] for f in d["findings"] if f["severity"] == "error"]
    assert any("1024 x 1024" in e and "2048 x 2048" in e for e in errors), errors


def test_a_wrong_stated_distance_is_an_error(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "c"
    shutil.copytree(campaign, folder)
    spec = json.loads((folder / "campaign.json").read_text())
    spec["rig"] = {"distance_mm": 16000.0}
    (folder / "campaign.json").write_text(json.dumps(spec))
    code, d = _doctor(folder, capsys, "--frames", "3")
    assert code == 1
    errors = [f["what"] for f in d["findings"] if f["severity"] == "error"]
    assert any("rig.distance_mm = 16000" in e and "remove it" in e for e in errors), errors
    # Every probed frame is refused, and says which prior refused it.
    assert all(f["error"] and "outside the scene prior" in f["error"] for f in d["frames"])
    assert np.isfinite(d["resolution"]["depth_mm"])
