"""Ours against OpenCV's plain default, in the same run, against the truth.

On rendered pairs of synthetic rigs of different shapes (support.calib_truth.rig_zoo: the
issue's rig with only the right camera toed in and strong distortion, a parallel rig, the
default converging rig, a wide rolled one) both calibrate the same detected corners:
(a) ``calibrate_stereo`` (the stereo bundle adjustment) and (b) OpenCV's default,
``cv2.calibrateCamera`` per camera then ``cv2.stereoCalibrate`` with
``CALIB_USE_INTRINSIC_GUESS``. Errors against ``SyntheticRig.calibration``: the worst
focal length and principal point of the two cameras (px), R (deg), T (mm).

On the real photographs (no truth), both are compared by the reprojection error of pairs
left out of the calibration.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import least_squares
from support.calib_truth import RigErrors, opencv_default, rendered_pairs, rig_errors, rig_zoo
from support.photos import CHESS, CHESS_IDS, gray

from flapscope.formats import Calibration, Target
from flapscope.synth.rig import SyntheticRig
from flapscope.vision.calibration import PairView, StereoCalibration, calibrate_stereo
from flapscope.vision.calibration_uncertainty import parameter_vector
from flapscope.vision.targets import TargetPoints, find_target

PAIRS = 10


@pytest.fixture(scope="module")
def renders() -> dict[str, tuple[SyntheticRig, list[PairView]]]:
    """Each rig's first 10 calibration pairs, rendered once for the module (13 s)."""
    return {name: (rig, rendered_pairs(rig, PAIRS)) for name, rig in rig_zoo().items()}


def _sigma(result: StereoCalibration) -> RigErrors:
    """One standard deviation of each figure, from our solve's reported std: the largest
    of the focal lengths' and of the principal points' (2-D), and the norms of the std of
    rvec (deg) and of T (mm)."""
    s = result.calibration.parameter_std
    return RigErrors(
        max(s[f"{c}.{p}"] for c in ("left", "right") for p in ("fx", "fy")),
        max(float(np.hypot(s[f"{c}.cx"], s[f"{c}.cy"])) for c in ("left", "right")),
        float(np.degrees(np.linalg.norm([s[f"rvec_rad.{a}"] for a in "xyz"]))),
        float(np.linalg.norm([s[f"T.{a}"] for a in "xyz"])),
    )


def _figures(e: RigErrors) -> NDArray[np.float64]:
    return np.array([e.focal_px, e.principal_px, e.rotation_deg, e.translation_mm])


@pytest.mark.parametrize("name", ["toe-right", "parallel", "converging", "rolled-wide"])
def test_ours_is_never_less_accurate_than_opencvs_default(
    renders: dict[str, tuple[SyntheticRig, list[PairView]]], name: str
) -> None:
    """Measured, 10 pairs a rig: the error of ours / OpenCV's default / the old default
    (each camera's intrinsics fixed in cv2.stereoCalibrate)::

        rig          focal px               principal px           R deg                     T mm
        toe-right    0.277 / 0.277 / 0.281  0.375 / 0.375 / 0.308  0.0255 / 0.0255 / 0.0387  0.169 / 0.169 / 0.582
        parallel     0.320 / 0.320 / 0.528  0.169 / 0.168 / 0.640  0.0039 / 0.0039 / 0.0705  2.189 / 2.186 / 1.806
        converging   0.379 / 0.379 / 0.689  0.277 / 0.277 / 1.164  0.0069 / 0.0069 / 0.0574  1.454 / 1.453 / 8.375
        rolled-wide  0.535 / 0.535 / 0.604  0.426 / 0.425 / 1.657  0.0124 / 0.0124 / 0.1052  1.007 / 1.008 / 2.639

    On clean corners ours and OpenCV's default solve the same least-squares problem and
    agree to about 1 % of a sigma (0.001 px of 0.43 px on the rolled rig's principal
    point), so the bound is: ours no further from the truth than OpenCV's default plus
    2 % of our reported sigma of that figure (which of the two stops nearer the truth
    within that is chance). Where they differ is on bad corners (the next test). Ours is
    also within 4 sigma of the truth on each figure.
    """
    rig, pairs = renders[name]
    ours = calibrate_stereo(pairs, rig.rig.image_size)
    theirs = opencv_default(pairs, rig.rig.image_size)
    truth = rig.calibration
    sigma = _figures(_sigma(ours))
    e_ours, e_theirs = _figures(rig_errors(ours.calibration, truth)), _figures(rig_errors(theirs, truth))
    assert not ours.report.dropped and len(ours.report.pairs) == PAIRS
    assert np.all(e_ours <= e_theirs + 0.02 * sigma), (e_ours, e_theirs, sigma)
    assert np.all(e_ours < 4.0 * sigma), (e_ours, sigma)


def _sigmas_between(a: Calibration, b: Calibration) -> NDArray[np.float64]:
    """(b - a) over a's standard deviations, parameter by parameter."""
    assert a.covariance is not None
    names = a.covariance.parameters
    return np.asarray(
        (parameter_vector(b, names) - parameter_vector(a, names)) / np.sqrt(np.diag(a.covariance.array))
    )


def test_a_corner_moved_by_5_px_is_named_and_does_not_move_the_rig(
    renders: dict[str, tuple[SyntheticRig, list[PairView]]],
) -> None:
    """The issue's rig; corner 20 of pair03's left image moved by (3, 4) px. Ours drops it
    in the left camera's own solve (residual 4.86 px, 170 robust sigmas) and names it.
    Every rig parameter stays within 0.25 sigma of the clean result: losing one corner's
    information moves a parameter by up to about sqrt(its leverage) ~ 0.2 sigma
    (measured 0.089 here, 0.01-0.20 for six choices of corner). OpenCV's default on the
    same corners moves by 5.6 sigma (bound > 1) and its errors against the truth grow
    (focal 0.28 -> 0.77 px, principal point 0.37 -> 1.61 px, R 0.026 -> 0.062 deg,
    T 0.17 -> 2.50 mm) while ours stay (0.30 px, 0.38 px, 0.026 deg, 0.17 mm): ours is
    more accurate on every figure."""
    rig, pairs = renders["toe-right"]
    size = rig.rig.image_size
    found = pairs[3].left
    assert isinstance(found, TargetPoints)
    moved = found.image_points.copy()
    moved[20] += (3.0, 4.0)
    bad = [replace(p, left=replace(found, image_points=moved)) if i == 3 else p for i, p in enumerate(pairs)]
    clean = calibrate_stereo(pairs, size)
    result = calibrate_stereo(bad, size)
    (corner,) = result.report.corners_dropped
    assert (corner.view, corner.camera, corner.corner) == ("pair03", "left", 20)
    assert 4.0 < corner.residual_px < 5.5 and corner.sigmas > 50
    assert result.report.to_dict()["corners_dropped"] == [corner.to_dict()]
    assert not result.report.dropped and len(result.report.pairs) == PAIRS
    shift_ours = float(np.abs(_sigmas_between(clean.calibration, result.calibration)).max())
    shift_cv = float(np.abs(_sigmas_between(clean.calibration, opencv_default(bad, size))).max())
    assert shift_ours < 0.25
    assert shift_cv > 1.0
    e_ours = _figures(rig_errors(result.calibration, rig.calibration))
    e_cv = _figures(rig_errors(opencv_default(bad, size), rig.calibration))
    assert np.all(e_ours < e_cv)


def _consistent_labels(pairs: list[PairView], size: tuple[int, int]) -> list[PairView]:
    """Right images relabelled from the other end of the board (180 deg) where that puts
    the right camera where the other pairs put it: a 9 x 6 chessboard's corners can be
    numbered from either end, and cv2.stereoCalibrate (unlike calibrate_stereo) does not
    look. Each camera is calibrated on its own (any numbering serves one camera), then
    each pair's relative translation is compared with the median."""
    obj = [np.float32(p.left.object_points) for p in pairs]  # type: ignore[union-attr]
    cams = {}
    for side in ("left", "right"):
        img = [np.float32(getattr(p, side).image_points) for p in pairs]
        cams[side] = cv2.calibrateCamera(obj, img, size, None, None)[1:3]

    def translation(p: PairView, right: NDArray[np.float64]) -> NDArray[np.float64]:
        assert isinstance(p.left, TargetPoints)
        _, rl, tl = cv2.solvePnP(p.left.object_points, p.left.image_points, *cams["left"])
        _, rr, tr = cv2.solvePnP(p.left.object_points, right, *cams["right"])
        R = cv2.Rodrigues(rr)[0] @ cv2.Rodrigues(rl)[0].T
        return np.asarray(tr.ravel() - R @ tl.ravel())

    plain = [translation(p, p.right.image_points) for p in pairs]  # type: ignore[union-attr]
    median = np.median(plain, axis=0)
    out = []
    for p, t in zip(pairs, plain, strict=True):
        assert isinstance(p.right, TargetPoints)
        flipped = p.right.image_points[::-1].copy()
        if np.linalg.norm(translation(p, flipped) - median) < np.linalg.norm(t - median):
            p = replace(p, right=replace(p.right, image_points=flipped))
        out.append(p)
    return out


def _held_out_residuals(cal: Calibration, pair: PairView) -> NDArray[np.float64]:
    """(2K, 2) px: both images' residuals of a pair that the calibration did not see, its
    one target pose (6 unknowns, left frame) fitted to both images through the rig."""
    assert isinstance(pair.left, TargetPoints) and isinstance(pair.right, TargetPoints)
    obj = pair.left.object_points
    K1, d1, K2, d2 = cal.left.K_array, cal.left.dist_array, cal.right.K_array, cal.right.dist_array
    rig_r = cv2.Rodrigues(cal.R_array)[0].ravel()
    _, r0, t0 = cv2.solvePnP(obj, pair.left.image_points, K1, d1)

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        a = cv2.projectPoints(obj, x[:3], x[3:], K1, d1)[0].reshape(-1, 2) - pair.left.image_points
        r3, t3 = cv2.composeRT(x[:3], x[3:], rig_r, cal.T_array)[:2]
        b = cv2.projectPoints(obj, r3, t3, K2, d2)[0].reshape(-1, 2) - pair.right.image_points
        return np.concatenate([a.ravel(), b.ravel()])

    fit = least_squares(residuals, np.r_[r0.ravel(), t0.ravel()], method="lm")
    return np.asarray(fit.fun, dtype=np.float64).reshape(-1, 2)


def test_real_photographs_predict_left_out_pairs_no_worse_than_opencvs_default() -> None:
    """No truth is known for OpenCV's 13 chessboard pairs (SOURCES.md), so the criterion is
    prediction: leave one pair out, calibrate from the other 12, fit the left-out pair's
    target pose to both its images through the calibration and take the residuals; over
    all 13, the RMS of the 2-D residual. A rig that is more accurate predicts new views
    better, whatever the noise of the corners (the same corners, ours, for both).

    Measured: ours 0.20600 px, OpenCV's default 0.20615 px (the old default, intrinsics
    fixed, 0.20699 px). The two solve the same problem but for one corner that ours drops
    in the 12 folds that hold pair 08 (its left corner 8, 0.70 px off, 5.3-5.6 robust
    sigmas). Bound: ours <= OpenCV's default x (1 + 1e-4); and 0.19-0.22 px, about the
    corners' own noise (per-camera RMS 0.18 px, SOURCES.md and test_calibration_real).
    """
    target = Target("chessboard", 9, 6, 1.0)
    pairs = []
    for i in CHESS_IDS:
        found = [find_target(gray(CHESS / f"{side}{i}.jpg"), target) for side in ("left", "right")]
        assert all(isinstance(f, TargetPoints) for f in found)
        pairs.append(PairView(i, found[0], found[1]))
    size = (640, 480)
    pairs = _consistent_labels(pairs, size)
    ours, theirs = [], []
    for k in range(len(pairs)):
        train = pairs[:k] + pairs[k + 1 :]
        ours.append(_held_out_residuals(calibrate_stereo(train, size).calibration, pairs[k]))
        theirs.append(_held_out_residuals(opencv_default(train, size), pairs[k]))
    rms_ours = float(np.sqrt(np.mean(np.sum(np.concatenate(ours) ** 2, axis=1))))
    rms_theirs = float(np.sqrt(np.mean(np.sum(np.concatenate(theirs) ** 2, axis=1))))
    assert rms_ours <= rms_theirs * (1 + 1e-4)
    assert 0.19 < rms_ours < 0.22


def test_the_reported_sigmas_match_the_actual_errors(
    renders: dict[str, tuple[SyntheticRig, list[PairView]]],
) -> None:
    """Each rig parameter's error against the truth over its reported standard deviation,
    z, on the four rendered rigs (four pose sets; 4 x 24 parameters). Rendered corners are
    not the independent Gaussian errors the covariance assumes (blur, the detector's
    small biases), so this is the test that counts. Measured: RMS of z 0.93 (toe-right
    0.87, parallel 0.56, converging 0.71, rolled-wide 1.37), mean e' Sigma^-1 e / P 1.02
    (0.70, 0.95, 0.90, 1.52); bounds 0.5-2 for both (a covariance off by a factor 2 in
    sigma fails them). Over 12 draws of Gaussian corner noise instead (no images,
    test_calibration_bundle) the same figures are 1.03 and 1.01."""
    zs, chi2 = [], []
    for rig, pairs in renders.values():
        cal = calibrate_stereo(pairs, rig.rig.image_size).calibration
        assert cal.covariance is not None
        names = cal.covariance.parameters
        e = parameter_vector(cal, names) - parameter_vector(rig.calibration, names)
        zs.append(e / np.sqrt(np.diag(cal.covariance.array)))
        chi2.append(float(e @ np.linalg.solve(cal.covariance.array, e)) / len(names))
    rms_z = float(np.sqrt(np.mean(np.square(zs))))
    assert 0.5 < rms_z < 2.0
    assert 0.5 < float(np.mean(chi2)) < 2.0
