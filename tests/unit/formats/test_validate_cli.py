"""`flapscope validate`: a summary for a valid campaign, every problem listed otherwise."""

from __future__ import annotations

from pathlib import Path

import pytest
import support.formats as fixtures

from flapscope.cli import main


def test_validate_prints_a_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = fixtures.write_campaign_folder(
        tmp_path / "c", sessions={"ref": fixtures.labelled("ref", "reference"), "m1": fixtures.labelled("m1")}
    )
    assert main(["validate", str(root)]) == 0
    out = capsys.readouterr().out
    assert "campaign 'tunnel-2026-hover': valid" in out
    assert "rotor: R 2100 mm, hinge 150 mm, 4 blades, ccw" in out
    assert "markers: 2 on blade(s) 0" in out
    assert "calibration: solved (baseline 1200.0 mm, RMS 0.120 px)" in out
    assert (
        "m1: measurement, 750 r/min, collective 4 deg (down), cyclic 1 deg, 6 frames over 2 revolutions"
        in out
    )


def test_validate_lists_every_problem_and_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = fixtures.write_campaign_folder(tmp_path / "c", sessions={"m1": fixtures.labelled("m1")})
    (root / "sessions/m1/left/r0000_a00.png").unlink()
    (root / "sessions/m1/right/r0001_a01.png").unlink()
    assert main(["validate", str(root)]) == 1
    err = capsys.readouterr().err
    assert "2 problem(s)" in err
    assert "sessions/m1/session.json: frames[0].left: 'left/r0000_a00.png' is not in the bundle" in err
    assert "sessions/m1/session.json: frames[4].right: 'right/r0001_a01.png' is not in the bundle" in err


def test_validate_missing_folder_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(tmp_path / "nope")]) == 2
    assert "no such folder or archive" in capsys.readouterr().err
