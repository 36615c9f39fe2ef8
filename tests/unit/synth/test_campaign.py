"""Written campaigns: determinism across worker counts, validation, truth files, the CLI."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from flapscope.cli import main
from flapscope.synth import CampaignOptions, FlapConfig, RigConfig, RotorConfig, State, SyntheticRig
from flapscope.synth.campaign import write_campaign


def tiny_rig(seed: int = 0) -> SyntheticRig:
    """A campaign of 2 states x 1 revolution x 6 azimuths at 512 px, 2 calibration pairs."""
    rig = dataclasses.replace(RigConfig(), image_size=(512, 512), baseline_mm=2000.0, calibration_pairs=2)
    rotor = dataclasses.replace(RotorConfig(), azimuths_per_rev=6)
    states = (State.make(50, 0, role="reference"), State.make(750, 4, approach="down", cyclic_deg=1.0))
    options = CampaignOptions(revolutions=1, drop_rate=0.2, underexposed_rate=0.05, glints_per_image=1.0)
    return SyntheticRig(rig, rotor, FlapConfig(), states, seed=seed, name="tiny", options=options)


def files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tiny") / "c"
    write_campaign(out, preset="small", revolutions=None, seed=5, workers=1, rig=tiny_rig(5))
    return out


def test_same_bytes_whatever_the_worker_count(campaign: Path, tmp_path: Path) -> None:
    other = tmp_path / "c2"
    write_campaign(other, preset="small", revolutions=None, seed=5, workers=2, rig=tiny_rig(5))
    a, b = files(campaign), files(other)
    assert sorted(a) == sorted(b)
    assert [k for k in a if a[k] != b[k]] == []


def test_written_campaign_validates_and_a_missing_image_is_named(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["validate", str(campaign)]) == 0
    out = capsys.readouterr().out
    assert "campaign 'tiny': valid" in out
    assert "750rpm-col4-down-cyc1.0: measurement" in out
    broken = tmp_path / "broken"
    broken.mkdir()
    for rel, data in files(campaign).items():
        (broken / rel).parent.mkdir(parents=True, exist_ok=True)
        (broken / rel).write_bytes(data)
    session = json.loads((broken / "sessions/50rpm-col0/session.json").read_text())
    gone = session["frames"][1]["right"]
    (broken / "sessions/50rpm-col0" / gone).unlink()
    assert main(["validate", str(broken)]) == 1
    err = capsys.readouterr().err
    assert f"sessions/50rpm-col0/session.json: frames[1].right: '{gone}' is not in the bundle" in err


def test_layout_and_truth_files(campaign: Path) -> None:
    camp = json.loads((campaign / "campaign.json").read_text())
    assert camp["calibration"] == "calibration-images.json"
    assert json.loads((campaign / "calibration.json").read_text())["format"] == "flapscope.calibration/1"
    cal_images = json.loads((campaign / "calibration-images.json").read_text())
    assert cal_images["target"] == {"type": "chessboard", "columns": 9, "rows": 6, "pitch_mm": 180.0}
    assert (campaign / "calib/left_01.png").is_file()
    truth = json.loads((campaign / "truth/rig.json").read_text())
    assert truth["format"] == "flapscope.synth-truth/1"
    for st in truth["states"]:
        session = json.loads((campaign / "sessions" / st["label"] / "session.json").read_text())
        written = {(f["revolution"], f["azimuth_index"]) for f in session["frames"]}
        dropped = {tuple(d) for d in st["dropped"]}
        # drop_rate 0.2 of 6 frames: exactly one frame is missing from each session.
        assert len(dropped) == 1 and not (written & dropped) and len(written) == 5
        with (campaign / "truth" / st["markers_file"]).open() as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 5 * 17
        assert {(int(r["revolution"]), int(r["azimuth_index"])) for r in rows} == written
    # flap.csv: model flap of the reference is zero; expected = frames mean - reference mean.
    with (campaign / "truth/flap.csv").open() as fh:
        flap = list(csv.DictReader(fh))
    assert len(flap) == 2 * 6 * 17
    ref = [r for r in flap if r["session"] == "50rpm-col0"]
    assert all(float(r["flap_model_mm"]) == 0.0 for r in ref)
    meas = [r for r in flap if r["session"] != "50rpm-col0" and int(r["n_frames"]) > 0]
    for r in meas:
        exp = float(r["flap_frames_mean_mm"]) - float(r["reference_frames_mean_mm"])
        assert float(r["flap_expected_mm"]) == pytest.approx(exp, abs=2e-6)
    r_h = np.array(truth["hub_to_rig"]["R"])
    np.testing.assert_allclose(r_h @ r_h.T, np.eye(3), atol=1e-12)


def test_cli_writes_a_campaign_and_refuses_a_full_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The command's path through argparse and write_campaign, on the tiny rig for speed.
    monkeypatch.setattr(SyntheticRig, "from_preset", classmethod(lambda cls, name, seed=0: tiny_rig(seed)))
    out = tmp_path / "cli"
    argv = [
        "synth",
        "campaign",
        str(out),
        "--preset",
        "small",
        "--revolutions",
        "1",
        "--seed",
        "2",
        "--quiet",
    ]
    assert main([*argv, "--workers", "1"]) == 0
    assert main(["validate", str(out)]) == 0
    capsys.readouterr()
    assert main([*argv, "--workers", "1"]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
