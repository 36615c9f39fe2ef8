"""`flapscope calibrate`: the JSON report on stdout, the spec's calibration file, the
single-camera mode, and a clear error (non-zero exit, message on stderr) for bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from flapscope.cli import main
from flapscope.formats import Calibration, FolderBundle, read_calibration_file, read_json

DATA = Path(__file__).parents[3].parent / "shared" / "data"
CHESS = DATA / "opencv_stereo_chessboard_9x6"
ACIRCLES = DATA / "opencv_acircles_grid"
CHESS_IDS = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14")


def calibration_images(folder: Path, ids: tuple[str, ...] = CHESS_IDS) -> Path:
    """A calibration-images file beside copies of the chessboard pairs, in calib/."""
    (folder / "calib").mkdir(parents=True)
    for i in ids:
        for side in ("left", "right"):
            shutil.copy(CHESS / f"{side}{i}.jpg", folder / "calib" / f"{side}{i}.jpg")
    doc = {
        "format": "flapscope.calibration-images/1",
        "image_size": [640, 480],
        "target": {"type": "chessboard", "columns": 9, "rows": 6, "pitch_mm": 1.0},
        "pairs": [{"left": f"calib/left{i}.jpg", "right": f"calib/right{i}.jpg"} for i in ids],
    }
    path = folder / "calibration-images.json"
    path.write_text(json.dumps(doc))
    return path


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(["calibrate", *args])
    except SystemExit as exc:  # argparse's own errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def report_of(out: str) -> dict[str, Any]:
    report = json.loads(out)
    assert isinstance(report, dict)
    return report


def test_stereo_writes_the_calibration_and_prints_the_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = calibration_images(tmp_path / "rig")
    code, out, err = run([str(source), "--out", str(tmp_path / "calibration.json")], capsys)
    assert code == 0, err
    report = report_of(out)
    assert report["status"] == "ok" and report["pairs_used"] == 13 and report["dropped"] == []
    assert report["baseline"] == pytest.approx(3.34, abs=0.03)
    assert report["left_rms_px"] < 0.42 and report["right_rms_px"] < 0.47
    assert len(report["pairs"]) == 13 and len(report["left"]["views"]) == 13
    solved = read_calibration_file(FolderBundle(tmp_path), "calibration.json")
    assert isinstance(solved, Calibration)
    assert solved.rms_px == pytest.approx(report["stereo_rms_px"], abs=1e-4)
    assert solved.baseline_mm == pytest.approx(report["baseline"], abs=1e-5)


def test_the_report_gives_each_parameters_std_and_the_file_its_covariance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The default solve is the bundle adjustment: the report's "std" names every rig
    parameter (docs/calibration.md) and agrees with the written covariance's diagonal; on
    these photos sigma(|T|) is 0.0016 squares of 3.33 and sigma(fx) 0.31 px (measured),
    one corner (left08's 8, 5.4 robust sigmas) is dropped and named."""
    source = calibration_images(tmp_path / "rig")
    code, out, err = run([str(source), "--out", str(tmp_path / "calibration.json")], capsys)
    assert code == 0, err
    report = report_of(out)
    assert report["method"] == "bundle" and report["intrinsics"] == "refined in the stereo solve"
    assert list(report["std"])[:4] == ["left.fx", "left.fy", "left.cx", "left.cy"]
    assert list(report["std"])[-6:] == ["rvec_rad.x", "rvec_rad.y", "rvec_rad.z", "T.x", "T.y", "T.z"]
    assert report["std"]["left.fx"] == pytest.approx(0.31, rel=0.2)
    assert report["baseline_std"] == pytest.approx(0.0016, rel=0.3)
    assert [(c["view"], c["camera"], c["corner"]) for c in report["corners_dropped"]] == [
        ("calib/left08.jpg | calib/right08.jpg", "left", 8)
    ]
    solved = read_calibration_file(FolderBundle(tmp_path), "calibration.json")
    assert isinstance(solved, Calibration) and solved.covariance is not None
    assert solved.covariance.parameters == tuple(report["std"])
    for name, value in solved.covariance.std().items():
        assert report["std"][name] == pytest.approx(value, rel=1e-3)


def test_method_opencv_is_the_old_solve(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--method opencv: cv2.stereoCalibrate with each camera's intrinsics fixed, every
    corner kept, no covariance; --refine-intrinsics and --fix-intrinsics exclude each
    other, and neither (nor --method) means anything to --camera-only."""
    source = calibration_images(tmp_path / "rig")
    code, out, err = run([str(source), "--method", "opencv", "--out", str(tmp_path / "cal.json")], capsys)
    assert code == 0, err
    report = report_of(out)
    assert report["method"] == "opencv" and report["intrinsics"] == "fixed per camera"
    assert "std" not in report and report["corners_dropped"] == []
    assert report["baseline"] == pytest.approx(3.34, abs=0.03)
    solved = read_calibration_file(FolderBundle(tmp_path), "cal.json")
    assert isinstance(solved, Calibration) and solved.covariance is None
    code, out, err = run([str(source), "--fix-intrinsics"], capsys)
    assert code == 0, err
    assert list(report_of(out)["std"]) == ["rvec_rad.x", "rvec_rad.y", "rvec_rad.z", "T.x", "T.y", "T.z"]
    code, _, err = run([str(source), "--fix-intrinsics", "--refine-intrinsics"], capsys)
    assert code == 2 and "not allowed with argument" in err
    image = str(CHESS / "left01.jpg")
    code, _, err = run(["--camera-only", image, "--target", "chessboard:9:6:1", "--method", "opencv"], capsys)
    assert code == 2 and "--method is for the stereo solve, not --camera-only" in err


def test_too_few_pairs_are_refused_with_the_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = calibration_images(tmp_path / "rig", CHESS_IDS[:4])
    code, out, err = run([str(source), "--out", str(tmp_path / "calibration.json")], capsys)
    assert code == 1
    assert report_of(out)["status"] == "refused"
    assert "refused: left camera: only 4 usable view(s), at least 6 are needed: take more views" in err
    assert not (tmp_path / "calibration.json").exists()
    # The bound is an option: 4 views are enough if the user says so.
    code, out, err = run([str(source), "--min-views", "4"], capsys)
    assert code == 0, err


def test_rms_bound_is_an_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = calibration_images(tmp_path / "rig")
    code, out, err = run([str(source), "--max-rms", "0.1"], capsys)
    assert code == 1 and "is over the bound of 0.1 px" in err
    assert report_of(out)["error"].startswith("left camera: RMS reprojection error 0.1")


def test_camera_only_calibrates_one_lens(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    images = [str(CHESS / f"left{i}.jpg") for i in CHESS_IDS]
    out_file = tmp_path / "camera.json"
    code, out, err = run(
        ["--camera-only", *images, "--target", "chessboard:9:6:1", "--out", str(out_file)], capsys
    )
    assert code == 0, err
    report = report_of(out)
    assert report["status"] == "ok" and report["views_used"] == 13 and report["rms_px"] < 0.42
    assert len(report["views"]) == 13 and report["views"][0]["view"].endswith("left01.jpg")
    camera = read_json(FolderBundle(tmp_path), "camera.json")
    assert camera["format"] == "flapscope.camera/1" and camera["image_size"] == [640, 480]
    assert len(camera["dist"]) == 5 and camera["rms_px"] == pytest.approx(report["rms_px"], abs=1e-4)


def test_camera_only_reports_views_it_cannot_use(capsys: pytest.CaptureFixture[str]) -> None:
    """acircles4 holds a 5x5 grid, not 7x13: dropped with the reason, the rest calibrate."""
    images = [str(ACIRCLES / f"acircles{i}.png") for i in (1, 2, 3, 4)]
    code, out, err = run(
        ["--camera-only", *images, "--target", "acircles:7:13:1", "--min-views", "3"], capsys
    )
    assert code == 0, err
    report = report_of(out)
    assert report["views_used"] == 3
    assert [d["view"] for d in report["dropped"]] == [images[3]]
    assert "asymmetric circle grid of 7x13 not found" in report["dropped"][0]["reason"]


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("chessboard:9:6", "expected TYPE:COLUMNS:ROWS:PITCH_MM"),
        ("hexagons:9:6:25", "unknown target type 'hexagons'"),
        ("chessboard:nine:6:25", "COLUMNS and ROWS must be whole numbers"),
        ("chessboard:1:6:25", "COLUMNS and ROWS must be at least 2"),
        ("chessboard:9:6:-3", "PITCH_MM must be a positive number"),
    ],
)
def test_a_malformed_target_is_an_error(
    target: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(["--camera-only", str(CHESS / "left01.jpg"), "--target", target], capsys)
    assert code == 2 and message in err and out == ""


def test_camera_only_needs_a_target(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["--camera-only", str(CHESS / "left01.jpg")], capsys)
    assert code == 2 and "--camera-only needs --target" in err


def test_a_missing_image_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["--camera-only", str(tmp_path / "nope.png"), "--target", "chessboard:9:6:1"], capsys)
    assert code == 2 and f"{tmp_path / 'nope.png'}: no such file" in err
    source = calibration_images(tmp_path / "rig", CHESS_IDS[:6])
    (source.parent / "calib" / "right03.jpg").unlink()
    code, _, err = run([str(source)], capsys)
    assert code == 2 and "pairs[2].right: 'calib/right03.jpg' is not in the bundle" in err


def test_an_unreadable_image_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image at all")
    code, _, err = run(["--camera-only", str(junk), "--target", "chessboard:9:6:1"], capsys)
    assert code == 2 and "junk.png: cannot be read as an image" in err
    source = calibration_images(tmp_path / "rig", CHESS_IDS[:6])
    # A JPEG's first bytes and then nothing: it passes the format check, not the decoder.
    (source.parent / "calib" / "left05.jpg").write_bytes(b"\xff\xd8\xff\xe0" + b"\x00" * 16)
    code, _, err = run([str(source)], capsys)
    assert code == 2 and "calib/left05.jpg: cannot be decoded" in err


def test_a_file_that_is_not_calibration_images_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run([str(tmp_path / "missing.json")], capsys)
    assert code == 2 and "missing.json: no such file" in err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "flapscope.calibration-images/1", "image_size": [640, 480]}))
    code, _, err = run([str(bad)], capsys)
    assert code == 2 and f"{bad}: target: is required but missing" in err and "pairs: is required" in err
    code, _, err = run([str(bad), str(bad)], capsys)
    assert code == 2 and "expected one calibration-images file" in err
