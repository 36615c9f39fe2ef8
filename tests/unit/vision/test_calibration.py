"""Calibration against truth without images: a target projected through a known camera pair
(cv2.projectPoints) in many poses, with 0.05 px of noise; and the refusals and drops."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from flapscope.formats import Target
from flapscope.vision.calibration import (
    CalibrationError,
    PairView,
    StereoReport,
    View,
    calibrate_camera,
    calibrate_stereo,
)
from flapscope.vision.targets import TargetMiss, TargetPoints, target_object_points

SIZE = (2048, 2048)
K_LEFT = np.array([[2200.0, 0.0, 1030.0], [0.0, 2201.0, 1015.0], [0.0, 0.0, 1.0]])
D_LEFT = np.array([-0.08, 0.05, 0.0004, -0.0003, 0.0])
K_RIGHT = np.array([[2215.0, 0.0, 1010.0], [0.0, 2214.0, 1028.0], [0.0, 0.0, 1.0]])
D_RIGHT = np.array([-0.07, 0.04, -0.0002, 0.0005, 0.0])
# The right camera 1.2 m to the right of the left one, turned 11.5 deg towards it.
R_TRUE = cv2.Rodrigues(np.array([0.01, -0.2, 0.005]))[0]
T_TRUE = -R_TRUE @ np.array([1200.0, 10.0, -20.0])
TARGET = Target("chessboard", 13, 9, 120.0)
NOISE_PX = 0.05


def _rotation(rx: float, ry: float, rz: float) -> NDArray[np.float64]:
    return cv2.Rodrigues(np.array([rx, ry, rz]))[0]  # type: ignore[no-any-return]


def projected_pairs(n: int, seed: int, *, noise_px: float = NOISE_PX) -> list[PairView]:
    """n views of TARGET, 3 to 5 m away, tilted up to 34 deg and rolled at random, wholly in
    both 2048 x 2048 images, with Gaussian noise of noise_px on each coordinate."""
    rng = np.random.default_rng(seed)
    obj = target_object_points(TARGET)
    centre = obj.mean(axis=0)
    r_right = cv2.Rodrigues(R_TRUE)[0]
    out: list[PairView] = []
    while len(out) < n:
        z = rng.uniform(3000.0, 5000.0)
        where = np.array([600.0 + rng.uniform(-0.32, 0.32) * z, rng.uniform(-0.32, 0.32) * z, z])
        pose = _rotation(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), 0.0) @ _rotation(
            0.0, 0.0, rng.uniform(-np.pi, np.pi)
        )
        X = (pose @ (obj - centre).T).T + where
        left = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K_LEFT, D_LEFT)[0].reshape(-1, 2)
        right = cv2.projectPoints(X, r_right, T_TRUE, K_RIGHT, D_RIGHT)[0].reshape(-1, 2)
        if not all(((p > 20) & (p < SIZE[0] - 20)).all() for p in (left, right)):
            continue
        left = left + rng.normal(0.0, noise_px, left.shape)
        right = right + rng.normal(0.0, noise_px, right.shape)
        grid = (TARGET.columns, TARGET.rows)
        out.append(
            PairView(
                f"pose{len(out):02d}",
                TargetPoints(obj, left, grid, "projected"),
                TargetPoints(obj, right, grid, "projected"),
            )
        )
    return out


def rotation_error_deg(R: NDArray[np.float64]) -> float:
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(R @ R_TRUE.T)[0])))


@pytest.fixture(scope="module")
def pairs() -> list[PairView]:
    return projected_pairs(20, seed=0)


def test_stereo_calibration_recovers_the_true_rig(pairs: list[PairView]) -> None:
    """Tolerances: over seeds 0-7 of this set-up the errors of the default solve (the
    stereo bundle adjustment) reach fx 0.018 %, principal point 0.64 px, R 0.012 deg,
    baseline 0.0097 %, T 0.61 mm; with each camera's intrinsics fixed (method="opencv",
    the former default) fx 0.034 %, 0.65 px, 0.022 deg, 0.011 %, 1.57 mm. The bounds,
    set for the former, are 2 to 6 times the adjustment's figures."""
    result = calibrate_stereo(pairs, SIZE, target=TARGET)
    cal = result.calibration
    for model, K in ((cal.left, K_LEFT), (cal.right, K_RIGHT)):
        k = model.K_array
        assert abs(k[0, 0] / K[0, 0] - 1) < 1e-3 and abs(k[1, 1] / K[1, 1] - 1) < 1e-3
        assert np.hypot(k[0, 2] - K[0, 2], k[1, 2] - K[1, 2]) < 1.5
    assert rotation_error_deg(cal.R_array) < 0.06
    assert abs(cal.baseline_mm / np.linalg.norm(T_TRUE) - 1) < 5e-4
    assert np.linalg.norm(cal.T_array - T_TRUE) < 4.0
    # 0.05 px on each coordinate is 0.05 x sqrt(2) = 0.0707 px of 2-D error.
    assert cal.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.1)
    assert len(result.report.pairs) == 20
    assert not result.report.dropped


def test_refined_intrinsics_stay_on_the_truth(pairs: list[PairView]) -> None:
    result = calibrate_stereo(pairs, SIZE, refine_intrinsics=True)
    cal = result.calibration
    assert abs(cal.left.K_array[0, 0] / K_LEFT[0, 0] - 1) < 1e-3
    assert abs(cal.baseline_mm / np.linalg.norm(T_TRUE) - 1) < 5e-4
    assert result.report.to_dict()["intrinsics"] == "refined in the stereo solve"


def test_single_camera_recovers_its_intrinsics(pairs: list[PairView]) -> None:
    result = calibrate_camera([View(p.name, p.left) for p in pairs], SIZE, camera="left")
    k = result.model.K_array
    assert abs(k[0, 0] / K_LEFT[0, 0] - 1) < 1e-3
    # Distortion: the image of a point at the corner of the field moves < 0.2 px.
    corner = np.array([[[0.45, 0.45, 1.0]]])
    truth = cv2.projectPoints(corner, np.zeros(3), np.zeros(3), K_LEFT, D_LEFT)[0]
    found = cv2.projectPoints(corner, np.zeros(3), np.zeros(3), k, result.model.dist_array)[0]
    assert np.linalg.norm(truth - found) < 0.2 + np.hypot(k[0, 2] - 1030.0, k[1, 2] - 1015.0)
    assert len(result.report.views) == 20
    assert all(0.03 < v.rms_px < 0.12 for v in result.report.views)


def test_report_is_json_with_the_figures(pairs: list[PairView]) -> None:
    report = calibrate_stereo(pairs, SIZE, target=TARGET).report.to_dict()
    again = json.loads(json.dumps(report))
    assert again["status"] == "ok"
    assert again["image_size"] == [2048, 2048]
    assert again["baseline"] == pytest.approx(np.linalg.norm(T_TRUE), rel=5e-4)
    assert again["pairs_used"] == 20 and again["pairs_dropped"] == 0
    assert {"left_rms_px", "right_rms_px", "stereo_rms_px", "pairs", "dropped", "left", "right"} <= set(again)
    assert len(again["left"]["views"]) == 20 and again["left"]["views"][0]["points"] == 13 * 9


def test_too_few_views_are_refused_with_what_to_do(pairs: list[PairView]) -> None:
    with pytest.raises(CalibrationError) as err:
        calibrate_stereo(pairs[:5], SIZE)
    assert "left camera: only 5 usable view(s), at least 6 are needed: take more views" in str(err.value)
    assert isinstance(err.value.report, StereoReport) and err.value.report.error is not None


def test_too_few_pairs_seen_by_both_cameras_are_refused(pairs: list[PairView]) -> None:
    """Each camera sees the target 7 times out of 10, but only 4 pairs see it in both."""
    miss = TargetMiss("chessboard with 13x9 inner corners not found")
    ten = [replace(p, left=miss) if i < 3 else p for i, p in enumerate(pairs[:10])]
    ten = [replace(p, right=miss) if 3 <= i < 6 else p for i, p in enumerate(ten)]
    with pytest.raises(CalibrationError) as err:
        calibrate_stereo(ten, SIZE)
    assert str(err.value).startswith("stereo: only 4 usable view(s), at least 6 are needed")
    report = err.value.report
    assert isinstance(report, StereoReport) and len(report.dropped) == 6
    assert report.dropped[0].reason == "left image: chessboard with 13x9 inner corners not found"
    assert report.left is not None and len(report.left.views) == 7


def test_rms_over_the_bound_is_refused(pairs: list[PairView]) -> None:
    noisy = projected_pairs(12, seed=1, noise_px=1.0)  # about 1.4 px RMS, over the 1.0 px default
    with pytest.raises(CalibrationError) as err:
        calibrate_stereo(noisy, SIZE)
    assert re.search(r"left camera: RMS reprojection error 1\.[34]\d\d px", str(err.value))
    assert "over the bound of 1 px" in str(err.value) and "check that the target's columns" in str(err.value)
    # The same bound, set below what good data give, refuses the stereo solve too.
    with pytest.raises(
        CalibrationError, match=r"RMS reprojection error 0\.07\d px is over the bound of 0\.06"
    ):
        calibrate_stereo(pairs, SIZE, max_rms_px=0.06)


def test_a_target_not_found_drops_its_pair_with_the_reason(pairs: list[PairView]) -> None:
    miss = TargetMiss("chessboard with 13x9 inner corners not found (findChessboardCorners and ...)")
    some = [replace(p, right=miss) if i == 4 else p for i, p in enumerate(pairs)]
    result = calibrate_stereo(some, SIZE)
    assert [(d.name, d.reason) for d in result.report.dropped] == [("pose04", f"right image: {miss.reason}")]
    assert len(result.report.pairs) == 19
    assert (
        result.report.left is not None and len(result.report.left.views) == 20
    )  # the left view still serves
    assert result.report.right is not None and [d.name for d in result.report.right.dropped] == ["pose04"]


def test_a_view_that_stands_out_is_dropped_and_the_solve_redone(pairs: list[PairView]) -> None:
    rng = np.random.default_rng(5)
    bad = pairs[7].left
    assert isinstance(bad, TargetPoints)
    blurred = replace(bad, image_points=bad.image_points + rng.normal(0.0, 1.5, bad.image_points.shape))
    some = [replace(p, left=blurred) if i == 7 else p for i, p in enumerate(pairs)]
    result = calibrate_stereo(some, SIZE)
    assert result.report.left is not None
    (dropped,) = result.report.left.dropped
    assert dropped.name == "pose07" and dropped.reason.startswith("view stands out: RMS 2.")
    assert [d.name for d in result.report.dropped] == ["pose07"]
    assert result.report.dropped[0].reason.startswith("left image: view stands out")
    assert result.calibration.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.1)


def test_a_pair_whose_target_moved_is_dropped_from_the_stereo_solve(pairs: list[PairView]) -> None:
    """Both images of pose03 are fine on their own, but the right one is of another pose."""
    other = projected_pairs(1, seed=99)[0]
    some = [replace(p, right=other.right) if i == 3 else p for i, p in enumerate(pairs)]
    result = calibrate_stereo(some, SIZE)
    assert [d.name for d in result.report.dropped] == ["pose03"]
    assert result.report.dropped[0].reason.startswith("stereo pair stands out: RMS")
    assert rotation_error_deg(result.calibration.R_array) < 0.06


def test_differently_labelled_images_of_a_pair_are_reconciled(pairs: list[PairView]) -> None:
    """A detector may label a chessboard from either end (180 deg); the stereo step finds
    the labelling that agrees with the other pairs instead of dropping the pair."""
    flipped = []
    for i, p in enumerate(pairs):
        if i in (2, 11) and isinstance(p.right, TargetPoints):
            p = replace(p, right=replace(p.right, image_points=p.right.image_points[::-1].copy()))
        flipped.append(p)
    result = calibrate_stereo(flipped, SIZE)
    assert not result.report.dropped
    assert result.calibration.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.1)
    assert rotation_error_deg(result.calibration.R_array) < 0.06
