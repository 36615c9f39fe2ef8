"""Rectification and order-along-the-blade matching, on exact geometry and on hand-built point sets."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.stereo import MatchOptions, Rectification, blade_direction, match_markers


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return SyntheticRig.from_preset("paper", seed=0)


def test_rectified_true_centres_share_a_row(rig: SyntheticRig) -> None:
    """Projections of one 3D point land on the same rectified row to 1e-6 px."""
    rect = Rectification.from_calibration(rig.calibration)
    tr = rig.frame_truth(rig.states[1], 0, 7)
    dy = rect.rectify_left(tr.uv_left)[:, 1] - rect.rectify_right(tr.uv_right)[:, 1]
    assert np.abs(dy).max() < 1e-6, f"row mismatch {np.abs(dy).max():.2e} px"


def _blade(
    n: int, angle_deg: float, *, d0: float = 500.0, slope: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """n markers 40 px apart on a line at ``angle_deg`` to the rectified rows, and their right images."""
    t = np.radians(angle_deg)
    s = np.arange(n) * 40.0
    left = np.stack([300.0 + s * np.cos(t), 900.0 + s * np.sin(t)], axis=1)
    right = left - np.stack([d0 + slope * s, np.zeros(n)], axis=1)
    return left, right


@pytest.mark.parametrize("angle_deg", [0.0, 0.5, 3.0, 20.0, 90.0])
def test_full_blade_pairs_in_order(angle_deg: float) -> None:
    left, right = _blade(17, angle_deg)
    rng = np.random.default_rng(1)
    perm = rng.permutation(17)  # detections come in no particular order
    m = match_markers(left, right[perm])
    assert np.array_equal(perm[m.right], m.left), f"{angle_deg} deg: wrong pairs"
    assert m.left.size == 17 and not m.rejected


@pytest.mark.parametrize("angle_deg", [0.0, 20.0])
def test_missing_and_extra_detections_keep_the_rest(angle_deg: float) -> None:
    """Right misses markers 4 and 11; left has a glint on the blade's row between two markers."""
    left, right = _blade(17, angle_deg)
    keep = np.setdiff1d(np.arange(17), [4, 11])
    glint = left[8] + np.array([20.0, 0.0])
    m = match_markers(np.vstack([left, glint]), right[keep])
    pairs = {(int(a), int(keep[b])) for a, b in zip(m.left, m.right, strict=True)}
    assert pairs == {(int(k), int(k)) for k in keep}, sorted(pairs)
    # Left markers 4 and 11 and the glint are unmatched: counted, not paired.
    assert sum(m.rejected.values()) == 3, m.rejected


def test_epipolar_outliers_are_rejected_with_a_reason() -> None:
    left, right = _blade(6, 30.0)
    right[2, 1] += 5.0  # off its row by 5 px
    m = match_markers(left, right)
    assert 2 not in m.left and m.left.size == 5
    assert m.rejected.get("no_epipolar_partner", 0) + m.rejected.get("off_blade_model", 0) == 2, m.rejected


def test_tolerance_grows_with_the_centres_sigma() -> None:
    left, right = _blade(3, 30.0)
    right[:, 1] += 2.0
    assert match_markers(left, right).left.size == 0
    wide = match_markers(left, right, sigma_left=np.full(3, 0.5), sigma_right=np.full(3, 0.5))
    assert wide.left.size == 3  # 4 sigma of the difference = 2.8 px


def test_shifted_views_along_the_rows_need_a_depth_prior() -> None:
    """Left sees markers 0-15, right 1-16 along the rows: by order alone a shift by one marker fits
    best; the disparity range of the rotor's depth (here 480-520 px) picks the true pairs."""
    left, right = _blade(17, 0.0)
    m_free = match_markers(left[:16], right[1:])
    assert m_free.left.size >= 15  # some alignment, possibly the shifted one
    opts = MatchOptions(min_disparity_px=480.0, max_disparity_px=520.0)
    m = match_markers(left[:16], right[1:], options=opts)
    assert np.array_equal(m.left, m.right + 1) and m.left.size == 15


def test_blade_direction_is_oriented() -> None:
    pts = np.array([[0.0, 0.0], [-10.0, -1.0], [10.0, 1.0]])
    u = blade_direction(pts)
    assert u[0] > 0 and abs(np.hypot(*u) - 1.0) < 1e-12


def test_no_detections_in_one_view() -> None:
    m = match_markers(np.zeros((3, 2)), np.zeros((0, 2)))
    assert m.left.size == 0 and m.rejected == {"no_epipolar_partner": 3}


def test_disparity_window_from_a_depth_range(rig: SyntheticRig) -> None:
    """f B / Z in rectified pixels: the rig's true points at ~5 m fall inside a 4.5-5.5 m window."""
    rect = Rectification.from_calibration(rig.calibration)
    tr = rig.frame_truth(rig.states[1], 0, 7)
    d = rect.rectify_left(tr.uv_left)[:, 0] - rect.rectify_right(tr.uv_right)[:, 0]
    opts = rect.match_options(4500.0, 5500.0)
    assert np.all((d > opts.min_disparity_px) & (d < opts.max_disparity_px)), (d, opts)
    assert opts.max_disparity_px / opts.min_disparity_px == pytest.approx(5500.0 / 4500.0)


def _baseline_blade(rig: SyntheticRig) -> tuple[Rectification, np.ndarray, np.ndarray]:
    """17 markers 90 mm apart on a line along the rectified rows at ~5 m, rectified in both views."""
    rect = Rectification.from_calibration(rig.calibration)
    along = rect.R1[0]  # the rectified x axis, in the rig frame
    start = np.array([-700.0, 150.0, 5000.0])
    pts = start + np.outer(np.arange(17) * 90.0, along)
    from flapscope.vision.measure import StereoRig

    sr = StereoRig.from_calibration(rig.calibration)
    return rect, rect.epipolar_left(sr.left.project(pts)), rect.epipolar_right(sr.right.project(pts))


def test_blade_along_the_baseline_with_one_end_missing(rig: SyntheticRig) -> None:
    """The tip leaves the left view: left sees 0-15, right 0-16. Shifting the pairing by one
    marker explains as many detections; the layout's pitch (90 mm) picks the true one, and
    without it the frame is refused as ambiguous rather than matched wrongly."""
    rect, lp, rp = _baseline_blade(rig)
    assert np.ptp(lp[:, 1]) < 5.0  # all on (nearly) one row
    m = match_markers(lp[:16], rp, camera=rect.epipolar_camera, options=MatchOptions(pitch_mm=90.0))
    assert np.array_equal(m.left, m.right) and m.left.size == 16, (m.left, m.right, m.rejected)
    blind = match_markers(lp[:16], rp)
    assert blind.left.size == 0 or np.array_equal(blind.left, blind.right), "matched wrongly"
    assert blind.rejected.get("ambiguous", 0) > 0 or blind.left.size == 16
