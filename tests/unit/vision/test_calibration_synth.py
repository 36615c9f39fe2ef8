"""Calibration from images rendered by the synthetic rig, against its true calibration.

The pairs go through the whole path of ``flapscope calibrate``: PNG files in a bundle, a
calibration-images object, detection, per-camera and stereo solves.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flapscope.formats import Calibration, CalibrationImages, FolderBundle, ImagePair
from flapscope.formats.images import encode_png
from flapscope.synth.rig import SyntheticRig
from flapscope.vision.calibration import StereoCalibration, calibrate_stereo_images


def rendered_calibration(
    folder: Path, kind: str, count: int
) -> tuple[StereoCalibration, Calibration, CalibrationImages]:
    rig = SyntheticRig.from_preset("small")
    pairs = []
    target = None
    for i in range(count):
        left, right, truth = rig.render_calibration_pair(i, kind)
        target = truth.target
        for side, image in (("left", left), ("right", right)):
            (folder / f"{side}_{i:02d}.png").write_bytes(encode_png(image))
        pairs.append(ImagePair(f"left_{i:02d}.png", f"right_{i:02d}.png"))
    assert target is not None
    h, w = left.shape
    images = CalibrationImages((w, h), target, tuple(pairs))
    return calibrate_stereo_images(images, FolderBundle(folder), min_views=6), rig.calibration, images


@pytest.mark.parametrize(("kind", "count"), [("chessboard", 8), ("acircles", 6)])
def test_rendered_pairs_give_the_true_calibration(tmp_path: Path, kind: str, count: int) -> None:
    """fx and baseline within 0.2 % of the truth, R within 0.1 deg, every pair used.
    Measured on the small preset (1024 x 1024) with the stereo bundle adjustment:
    chessboard 8 pairs fx -0.04 / -0.03 %, baseline -0.02 %, R 0.025 deg, RMS 0.036 px;
    acircles 6-8 pairs fx within 0.016 %, baseline -0.03 %, R 0.011 deg, RMS 0.011 px.
    (With each camera's intrinsics fixed, the former default: R 0.054 and 0.022 deg,
    baseline -0.02 and -0.06 %.)"""
    result, truth, images = rendered_calibration(tmp_path, kind, count)
    cal = result.calibration
    assert len(result.report.pairs) == count and not result.report.dropped, result.report.dropped
    for found, true in ((cal.left, truth.left), (cal.right, truth.right)):
        assert abs(found.K[0][0] / true.K[0][0] - 1) < 2e-3
        assert abs(found.K[1][1] / true.K[1][1] - 1) < 2e-3
    assert abs(cal.baseline_mm / truth.baseline_mm - 1) < 2e-3
    rotation_error = np.degrees(np.linalg.norm(cv2.Rodrigues(cal.R_array @ truth.R_array.T)[0]))
    assert rotation_error < 0.1
    assert cal.rms_px is not None and cal.rms_px < 0.1
    assert cal.image_size == images.image_size == truth.image_size
