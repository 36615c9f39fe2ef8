"""Calibration on the real photographs of ../shared/data (SOURCES.md), against what OpenCV's
own defaults give on the same images, computed here."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from support.photos import ACIRCLES, ACIRCLES_GRIDS, CHESS, CHESS_IDS, gray

from flapscope.formats import CalibrationImages, FolderBundle, ImagePair, Target
from flapscope.vision.calibration import View, calibrate_camera, calibrate_stereo_images
from flapscope.vision.targets import TargetPoints, find_target


def opencv_sample_rms() -> dict[str, float]:
    """What OpenCV's stereo_calib sample does: findChessboardCorners, cornerSubPix with an
    11 px half-window (30 iterations, eps 0.01), calibrateCamera with the default model per
    camera, stereoCalibrate with those intrinsics fixed."""
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
    corners: dict[str, list[NDArray[np.float32]]] = {}
    models = {}
    out: dict[str, float] = {}
    for side in ("left", "right"):
        corners[side] = []
        for i in CHESS_IDS:
            img = gray(CHESS / f"{side}{i}.jpg")
            ok, c = cv2.findChessboardCorners(
                img, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            )
            assert ok
            corners[side].append(cv2.cornerSubPix(img, c, (11, 11), (-1, -1), criteria))
        rms, K, d, _, _ = cv2.calibrateCamera([obj] * 13, corners[side], (640, 480), None, None)
        out[side] = float(rms)
        models[side] = (K, d)
    (K1, d1), (K2, d2) = models["left"], models["right"]
    stereo = cv2.stereoCalibrate(
        [obj] * 13,
        corners["left"],
        corners["right"],
        K1,
        d1,
        K2,
        d2,
        (640, 480),
        flags=cv2.CALIB_FIX_INTRINSIC,
    )
    out["stereo"] = float(stereo[0])
    out["baseline"] = float(np.linalg.norm(stereo[6]))
    return out


def test_chessboard_stereo_pairs_calibrate_better_than_opencvs_sample() -> None:
    """All 13 pairs used; each camera's RMS no worse than OpenCV's (0.41 / 0.46 px, measured
    here); the baseline 3.34 +- 0.03 squares (SOURCES.md)."""
    images = CalibrationImages(
        (640, 480),
        Target("chessboard", 9, 6, 1.0),
        tuple(ImagePair(f"left{i}.jpg", f"right{i}.jpg") for i in CHESS_IDS),
    )
    result = calibrate_stereo_images(images, FolderBundle(CHESS))
    report = result.report
    reference = opencv_sample_rms()
    assert reference["left"] == pytest.approx(0.41, abs=0.01) and reference["right"] == pytest.approx(
        0.46, abs=0.01
    )
    assert report.left is not None and report.right is not None
    assert len(report.pairs) == 13 and not report.dropped
    assert report.left.rms_px is not None and report.right.rms_px is not None
    assert report.left.rms_px <= min(0.42, reference["left"])
    assert report.right.rms_px <= min(0.47, reference["right"])
    assert report.stereo_rms_px is not None and report.stereo_rms_px <= reference["stereo"]
    assert result.calibration.baseline_mm == pytest.approx(3.34, abs=0.03)
    assert result.calibration.rms_px == report.stereo_rms_px
    # The right camera sits to the right of the left one: X_right = X_left + T, T_x < 0.
    assert result.calibration.T[0] < -3.2


def test_asymmetric_grids_of_three_sizes_calibrate_one_camera() -> None:
    """The 9 views hold grids of three sizes; calibrateCamera takes per-view object points.
    With OpenCV's findCirclesGrid centres SOURCES.md gives about 0.25 px: ours are those
    centres, so the RMS matches OpenCV's own calibration on them (computed here)."""
    views = []
    for index, (cols, rows) in ACIRCLES_GRIDS.items():
        found = find_target(gray(ACIRCLES / f"acircles{index}.png"), Target("acircles", cols, rows, 1.0))
        assert isinstance(found, TargetPoints), found
        views.append(View(f"acircles{index}.png", found))
    result = calibrate_camera(views, (640, 480))
    assert len(result.report.views) == 9 and not result.report.dropped
    assert {v.points for v in result.report.views} == {91, 25, 27}

    obj, img = [], []
    for index, (cols, rows) in ACIRCLES_GRIDS.items():
        ok, c = cv2.findCirclesGrid(
            gray(ACIRCLES / f"acircles{index}.png"), (cols, rows), flags=cv2.CALIB_CB_ASYMMETRIC_GRID
        )
        assert ok
        obj.append(np.array([((2 * j + i % 2), i, 0) for i in range(rows) for j in range(cols)], np.float32))
        img.append(c)
    opencv_rms = float(cv2.calibrateCamera(obj, img, (640, 480), None, None)[0])
    assert opencv_rms == pytest.approx(0.25, abs=0.005)
    assert result.rms_px <= opencv_rms + 1e-3
