"""The stereo bundle adjustment on target corners projected through a known camera pair
(support.calib_truth.ProjectedRig: 2048 x 2048 px, 13 x 9 corners, Gaussian noise of 0.05 px
a coordinate, no images): its Jacobians, its minimum, the views it takes from one camera,
the corners and views it drops, and its covariance against the truth over many draws."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from support.calib_truth import ProjectedRig, opencv_default

from flapscope.formats import Calibration, CameraModel, parse_calibration
from flapscope.vision.calibration import PairView, calibrate_stereo
from flapscope.vision.calibration_bundle import (
    BundleImage,
    BundleStart,
    _Layout,
    _project,
    bundle_adjust,
    rig_parameter_names,
)
from flapscope.vision.calibration_uncertainty import parameter_vector
from flapscope.vision.targets import TargetMiss, TargetPoints

RIG = ProjectedRig()
SIZE = RIG.size
TRUTH = RIG.calibration
NAMES = rig_parameter_names("k1k2p1p2k3")


@pytest.fixture(scope="module")
def pairs() -> list[PairView]:
    return RIG.pairs(16, seed=0)


def _points(p: PairView) -> tuple[TargetPoints, TargetPoints]:
    assert isinstance(p.left, TargetPoints) and isinstance(p.right, TargetPoints)
    return p.left, p.right


def _sigmas(cal: Calibration, other: Calibration) -> np.ndarray:
    """(other - cal) / cal's standard deviation, parameter by parameter (NAMES order)."""
    assert cal.covariance is not None and cal.covariance.parameters == NAMES
    std = np.sqrt(np.diag(cal.covariance.array))
    return np.asarray((parameter_vector(other, NAMES) - parameter_vector(cal, NAMES)) / std)


def _images_and_start(pairs: list[PairView]) -> tuple[list[BundleImage], BundleStart]:
    """The pairs as bundle images (right points labelled in reverse: label k is the
    detector's point K-1-k), started from the truth with each pose by solvePnP."""
    images, poses = [], []
    for v, p in enumerate(pairs):
        lp, rp = _points(p)
        k = len(lp.image_points)
        rev = np.arange(k)[::-1].copy()
        images.append(BundleImage(p.name, 0, v, False, lp.object_points, lp.image_points, np.arange(k)))
        images.append(BundleImage(p.name, 1, v, True, rp.object_points, rp.image_points, rev))
        _, r, t = cv2.solvePnP(lp.object_points, lp.image_points, TRUTH.left.K_array, TRUTH.left.dist_array)
        poses.append(np.r_[r.ravel(), t.ravel()])
    start = BundleStart(
        (TRUTH.left.K_array, TRUTH.right.K_array),
        (TRUTH.left.dist_array, TRUTH.right.dist_array),
        np.asarray(cv2.Rodrigues(TRUTH.R_array)[0]).ravel(),
        TRUTH.T_array,
        np.array(poses),
    )
    return images, start


def _with_moved(
    pairs: list[PairView], index: int, side: str, corners: dict[int, tuple[float, float]]
) -> list[PairView]:
    found = getattr(pairs[index], side)
    assert isinstance(found, TargetPoints)
    moved = found.image_points.copy()
    for k, d in corners.items():
        moved[k] += d
    out = list(pairs)
    out[index] = replace(pairs[index], **{side: replace(found, image_points=moved)})
    return out


def test_jacobians_match_central_differences(pairs: list[PairView]) -> None:
    """The analytic Jacobians (cv2.projectPoints chained through cv2.composeRT) agree with
    central differences to 1e-6 of their largest entry (measured: 2e-10 for the rig
    block, 4e-9 for the pose block: the rounding of the differences)."""
    images, start = _images_and_start(pairs[:1])
    layout = _Layout("k1k2p1p2k3", True, 1)
    g = layout.pack(start)
    pose = start.poses[0]

    def res(gg: np.ndarray, pp: np.ndarray, im: BundleImage) -> np.ndarray:
        return _project(im, gg, pp, layout, jacobian=False)[0]

    for im in images:
        _, jg, jv = _project(im, g, pose, layout, jacobian=True)
        assert jg is not None and jv is not None
        num_g = np.zeros_like(jg)
        for k in range(layout.full):
            step = np.zeros_like(g)
            step[k] = 1e-6 * max(1.0, abs(g[k]))
            num_g[:, k] = (res(g + step, pose, im) - res(g - step, pose, im)) / (2 * step[k])
        num_v = np.zeros_like(jv)
        for k in range(6):
            step = np.zeros(6)
            step[k] = 1e-7
            num_v[:, k] = (res(g, pose + step, im) - res(g, pose - step, im)) / 2e-7
        assert np.abs(num_g - jg).max() < 1e-6 * np.abs(jg).max()
        assert np.abs(num_v - jv).max() < 1e-6 * np.abs(jv).max()


def test_the_adjustment_reaches_the_minimum_that_opencv_reaches(pairs: list[PairView]) -> None:
    """cv2.stereoCalibrate with CALIB_USE_INTRINSIC_GUESS minimises the same sum of squares
    over the same unknowns; run to convergence (100 iterations, eps 1e-12) it finds the
    same point. Measured: the parameters agree to 0.0012 of their standard deviation and
    ours has the lower sum of squares (by 4.7e-9 of it); bounds 0.01 sigma and 1e-9."""
    result = calibrate_stereo(pairs, SIZE, corner_sigma=None)
    obj = [np.float32(_points(p)[0].object_points) for p in pairs]
    left = [np.float32(_points(p)[0].image_points) for p in pairs]
    right = [np.float32(_points(p)[1].image_points) for p in pairs]
    K1, d1 = cv2.calibrateCamera(obj, left, SIZE, None, None)[1:3]
    K2, d2 = cv2.calibrateCamera(obj, right, SIZE, None, None)[1:3]
    out = cv2.stereoCalibrateExtended(
        obj,
        left,
        right,
        K1,
        d1,
        K2,
        d2,
        SIZE,
        np.eye(3),
        np.zeros((3, 1)),
        flags=cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12),
    )
    cal = result.calibration
    theirs = replace(
        cal,
        left=CameraModel.from_arrays(out[1], out[2]),
        right=CameraModel.from_arrays(out[3], out[4]),
        R=tuple(tuple(float(v) for v in row) for row in out[5]),
        T=tuple(float(v) for v in np.ravel(out[6])),
    )
    assert np.abs(_sigmas(cal, theirs)).max() < 0.01
    n_obs = 2 * sum(len(_points(p)[0].image_points) for p in pairs)
    assert cal.rms_px is not None
    ours = cal.rms_px**2 * n_obs
    r_rig = cv2.Rodrigues(out[5])[0].ravel()
    theirs_ssr = 0.0
    for p, rv, tv in zip(pairs, out[9], out[10], strict=True):
        lp, rp = _points(p)
        a = cv2.projectPoints(lp.object_points, rv, tv, out[1], out[2])[0].reshape(-1, 2) - lp.image_points
        r3, t3 = cv2.composeRT(rv.ravel(), tv.ravel(), r_rig, np.ravel(out[6]))[:2]
        b = cv2.projectPoints(rp.object_points, r3, t3, out[3], out[4])[0].reshape(-1, 2) - rp.image_points
        theirs_ssr += float((a**2).sum() + (b**2).sum())
    assert ours <= theirs_ssr * (1 + 1e-9)


def test_views_that_one_camera_saw_refine_its_intrinsics(pairs: list[PairView]) -> None:
    """Pairs 10-15 lose their right image: their left images still serve the left camera
    in the adjustment, each with its own pose. Against the 10 pairs alone, the standard
    deviations of the left fx, cx and k1 fall to 0.91, 0.92 and 0.88 (seed 0; 0.77-0.92
    over seeds 0-2; bound 0.95: a view of one camera is worth less than a pair, whose
    pose both images fix), no parameter's rises (bound 1.01: the residual sigma itself
    varies by 0.5 %), and the left intrinsics stay within 4 sigma of the truth."""
    miss = TargetMiss("chessboard with 13x9 inner corners not found")
    some = [replace(p, right=miss) if i >= 10 else p for i, p in enumerate(pairs)]
    with_singles = calibrate_stereo(some, SIZE)
    pairs_only = calibrate_stereo(pairs[:10], SIZE)
    report = with_singles.report
    assert [v.name for v in report.single_views] == [f"left: pose{i:02d}" for i in range(10, 16)]
    assert all(v.points == 117 for v in report.single_views)
    assert len(report.pairs) == 10
    s1, s0 = with_singles.calibration.parameter_std, pairs_only.calibration.parameter_std
    for name in ("left.fx", "left.cx", "left.k1"):
        assert s1[name] < 0.95 * s0[name], name
    assert all(s1[n] < 1.01 * s0[n] for n in NAMES)
    z = _sigmas(with_singles.calibration, TRUTH)
    assert np.abs(z[: NAMES.index("left.k3") + 1]).max() < 4.0
    single = report.to_dict()["single_views"][0]
    assert single["view"] == "left: pose10" and single["points"] == 117
    assert single["rms_px"] == pytest.approx(0.05 * np.sqrt(2), rel=0.2)


def test_a_mislocated_corner_is_dropped_named_and_leaves_no_bias(pairs: list[PairView]) -> None:
    """Corner 40 of pose05's left image moved by (3, 4) px: the left camera's own solve
    finds it at 4.86 px (97 robust sigmas) and drops it; the calibration moves from the
    clean one by 0.017 sigma at most (bound 0.1). OpenCV's default on the same corners is
    pulled by up to 3.0 sigma (the left k1, k2, k3; the focal lengths by 1.3; bound > 1)."""
    clean = calibrate_stereo(pairs, SIZE)
    bad = _with_moved(pairs, 5, "left", {40: (3.0, 4.0)})
    result = calibrate_stereo(bad, SIZE)
    (corner,) = result.report.corners_dropped
    assert (corner.view, corner.camera, corner.corner, corner.stage) == ("pose05", "left", 40, "left camera")
    assert 4.0 < corner.residual_px < 5.5 and corner.sigmas > 50
    assert not result.report.dropped and len(result.report.pairs) == 16
    assert result.report.to_dict()["corners_dropped"][0]["corner"] == 40
    assert np.abs(_sigmas(clean.calibration, result.calibration)).max() < 0.1
    assert np.abs(_sigmas(clean.calibration, opencv_default(bad, SIZE))).max() > 1.0


def test_the_adjustment_names_a_stereo_corner_in_the_detectors_order(pairs: list[PairView]) -> None:
    """A right corner moved by 2 px, given straight to bundle_adjust (no per-camera solve
    before it): dropped there, named by its label (the detector's index: the right points
    are labelled in reverse here) with its residual (2.02 px measured), the others kept;
    sigma stays the noise's 0.05 px."""
    images, start = _images_and_start(pairs[:8])
    k = 30  # position in the adjustment's order; label 116 - 30 = 86
    moved = images[7].image_points.copy()
    moved[k] += (1.2, -1.6)
    images[7] = replace(images[7], image_points=moved)
    result = bundle_adjust(images, start)
    (corner,) = result.dropped_corners
    assert (corner.view, corner.camera, corner.corner) == ("pose03", "right", 116 - k)
    assert corner.stage == "stereo bundle adjustment" and 1.7 < corner.residual_px < 2.3
    assert not result.active[7][k] and sum(int(a.sum()) for a in result.active) == 16 * 117 - 1
    assert result.sigma_px == pytest.approx(0.05, rel=0.1)


def test_a_view_with_many_bad_corners_is_dropped_whole(pairs: list[PairView]) -> None:
    """30 of pose02's 117 left corners moved by 1 px (26 %, over the 20 % that separate a
    few bad corners from a bad view): the whole view goes, with the reason, and the rest
    of the solve is as good as without it (RMS 0.07 px)."""
    images, start = _images_and_start(pairs[:8])
    rng = np.random.default_rng(3)
    moved = images[4].image_points.copy()
    angles = rng.uniform(0, 2 * np.pi, 30)
    moved[:30] += np.column_stack([np.cos(angles), np.sin(angles)])
    images[4] = replace(images[4], image_points=moved)
    result = bundle_adjust(images, start)
    assert list(result.dropped_views) == [2]
    assert result.dropped_views[2].startswith("left image: more than 20% of its 117 corners stand out")
    assert not result.active[4].any() and not result.active[5].any()
    assert not result.dropped_corners
    assert result.rms_px == pytest.approx(0.05 * np.sqrt(2), rel=0.1)


def test_fixed_intrinsics_give_opencvs_fixed_solution_with_its_covariance(pairs: list[PairView]) -> None:
    """refine_intrinsics=False keeps each camera's own intrinsics and adjusts R, T and the
    poses: the same least-squares problem as cv2.stereoCalibrate with CALIB_FIX_INTRINSIC
    (agreement measured 0.0007 sigma; bound 0.02), its covariance over the six rig
    parameters only."""
    fixed = calibrate_stereo(pairs, SIZE, refine_intrinsics=False)
    legacy = calibrate_stereo(pairs, SIZE, method="opencv")
    cal = fixed.calibration
    assert cal.covariance is not None and cal.covariance.parameters == NAMES[-6:]
    assert cal.left == legacy.calibration.left and cal.right == legacy.calibration.right
    std = np.sqrt(np.diag(cal.covariance.array))
    diff = parameter_vector(legacy.calibration, NAMES[-6:]) - parameter_vector(cal, NAMES[-6:])
    assert np.abs(diff / std).max() < 0.02
    assert fixed.report.to_dict()["intrinsics"] == "fixed per camera"


def test_method_opencv_is_the_old_path_without_covariance(pairs: list[PairView]) -> None:
    result = calibrate_stereo(pairs, SIZE, method="opencv")
    assert result.calibration.covariance is None and result.calibration.std is None
    report = result.report.to_dict()
    assert report["method"] == "opencv" and "std" not in report and report["corners_dropped"] == []
    with pytest.raises(ValueError, match="method must be 'bundle' or 'opencv'"):
        calibrate_stereo(pairs, SIZE, method="zhang")  # type: ignore[arg-type]


def test_the_calibration_file_carries_the_covariance_and_the_report_the_std(pairs: list[PairView]) -> None:
    """calibration.json gains the optional covariance and std (docs/calibration.md); it
    reads back equal; the report's std are the covariance's, to 4 significant digits."""
    result = calibrate_stereo(pairs, SIZE)
    cal = result.calibration
    doc = cal.to_dict()
    assert doc["covariance"]["parameters"] == list(NAMES) and len(doc["covariance"]["matrix"]) == len(NAMES)
    assert set(doc["std"]) == set(NAMES)
    assert parse_calibration(doc, "calibration.json") == cal
    report = result.report.to_dict()
    for name, value in report["std"].items():
        assert value == pytest.approx(doc["std"][name], rel=1e-3)
    # 0.05 px over 16 x 117 corners a camera: measured 0.18 px.
    assert report["std"]["left.fx"] == pytest.approx(0.18, rel=0.3)
    assert report["baseline_std"] > 0 and report["sigma_px"] == pytest.approx(0.05, rel=0.1)


def test_the_covariance_matches_the_scatter_over_noise_draws() -> None:
    """12 noise and pose draws of 10 pairs: each rig parameter's error against the truth,
    over its reported standard deviation, z. If the covariance is right, z is N(0, 1) and
    e' Sigma^-1 e / P (P = 24) averages 1. Measured over these 12 draws: RMS of z 1.03,
    mean chi2/P 1.01 (0.68-1.41 draw by draw); bounds 0.8-1.25 (about 3 standard errors
    of the mean of 12 draws of chi2/P, whose sd is sqrt(2/24) = 0.29)."""
    zs, chi2 = [], []
    for seed in range(12):
        cal = calibrate_stereo(RIG.pairs(10, seed=100 + seed), SIZE).calibration
        assert cal.covariance is not None
        e = parameter_vector(cal, NAMES) - parameter_vector(TRUTH, NAMES)
        zs.append(e / np.sqrt(np.diag(cal.covariance.array)))
        chi2.append(float(e @ np.linalg.solve(cal.covariance.array, e)) / len(NAMES))
    rms_z = float(np.sqrt(np.mean(np.square(zs))))
    assert 0.8 < rms_z < 1.25, rms_z
    assert 0.8 < float(np.mean(chi2)) < 1.25, chi2


@pytest.mark.parametrize(("distortion", "free"), [("k1k2", 2), ("k1k2p1p2", 4), ("rational", 8)])
def test_every_distortion_model_is_adjusted(pairs: list[PairView], distortion: str, free: int) -> None:
    """Each model's free coefficients are unknowns (and named in the covariance); the rest
    stay OpenCV's fixed zeros. The true distortion has p1, p2 (k3 = 0): k1k2, without
    them, fits worse than the 5-coefficient model (RMS measured 0.0745 against 0.0700
    px; bound a ratio of 1.03-1.15), the others fit the noise (0.0707 px, within 10 %)."""
    result = calibrate_stereo(pairs, SIZE, distortion=distortion)  # type: ignore[arg-type]
    cal = result.calibration
    assert cal.covariance is not None
    names = cal.covariance.parameters
    assert len(names) == 2 * (4 + free) + 6
    every = ("left.k1", "left.k2", "left.p1", "left.p2", "left.k3", "left.k4", "left.k5", "left.k6")
    assert names[4 : 4 + free] == every[:free]
    assert len(cal.left.dist) == (8 if distortion == "rational" else 5)
    assert cal.rms_px is not None
    if distortion == "k1k2":
        assert cal.left.dist[2:] == (0.0, 0.0, 0.0)
        full = calibrate_stereo(pairs, SIZE).calibration.rms_px
        assert full is not None and 1.03 < cal.rms_px / full < 1.15
    else:
        assert cal.rms_px == pytest.approx(0.05 * np.sqrt(2), rel=0.1)


def test_views_that_leave_the_rig_undetermined_are_refused(pairs: list[PairView]) -> None:
    """Left images alone say nothing of the right camera or of R, T (their columns of the
    Jacobian are zero): refused, not a covariance of nonsense. One flat view fixes the
    cameras only weakly, through perspective and distortion: not refused, but its
    standard deviations say so (measured: fx 129 px against 0.8 px from three views)."""
    images, start = _images_and_start(pairs[:4])
    with pytest.raises(ValueError, match="the views do not determine every rig parameter"):
        bundle_adjust([im for im in images if im.camera == 0], start)
    images, start = _images_and_start(pairs[:1])
    one = bundle_adjust(images, start)
    images, start = _images_and_start(pairs[:3])
    three = bundle_adjust(images, start)
    assert one.std["left.fx"] > 50 * three.std["left.fx"]
