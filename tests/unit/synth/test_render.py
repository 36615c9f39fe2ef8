"""The renderer against analytic truth: disk centroids, perspective bias, corners, noise."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from flapscope.formats import Target
from flapscope.synth import SyntheticRig, preset
from flapscope.synth.geometry import project_points
from flapscope.synth.raster import DiskPattern, Plane, polygon_centroid, render_plane


@pytest.fixture(scope="module")
def small() -> SyntheticRig:
    return SyntheticRig.from_preset("small", seed=0)


def window_centroid(img: np.ndarray, centre: np.ndarray, radius_px: float, level: float) -> np.ndarray:
    """Intensity centroid (x, y) of ``img - level`` in a disk of ``radius_px`` about ``centre``."""
    x0, x1 = int(centre[0] - radius_px - 2), int(centre[0] + radius_px + 3)
    y0, y1 = int(centre[1] - radius_px - 2), int(centre[1] + radius_px + 3)
    ys, xs = np.mgrid[y0:y1, x0:x1].astype(float)
    sub = img[y0:y1, x0:x1].astype(float) - level
    wgt = sub * (((xs - centre[0]) ** 2 + (ys - centre[1]) ** 2) <= radius_px**2)
    return np.array([(wgt * xs).sum() / wgt.sum(), (wgt * ys).sum() / wgt.sum()])


def test_tilted_disk_centroid_carries_the_computed_perspective_bias(small: SyntheticRig) -> None:
    # A 200 mm disk tilted 45 deg at 5 m, off-axis: its image's area centroid is not the
    # image of its centre. The rendered intensity centroid must match the analytic area
    # centroid (projected outline, 720 vertices) to 0.01 px (supersampling and 8-bit-free
    # float image: measured 0.002 px), while the bias itself is far above that.
    cam = small.geometry.left
    centre = np.array([450.0, -380.0, 5000.0])
    tilt = math.radians(45.0)
    e1 = np.array([math.cos(tilt), 0.0, math.sin(tilt)])
    e2 = np.array([0.0, 1.0, 0.0])
    radius = 100.0
    a = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    outline = centre + radius * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    area_centroid, _ = polygon_centroid(project_points(outline, cam))
    uv = project_points(centre[None], cam)[0]
    bias = area_centroid - uv
    assert np.hypot(*bias) > 0.1
    x0, y0 = int(uv[0]) - 20, int(uv[1]) - 30
    bg = np.full((60, 40), 30.0)
    img = render_plane(cam, bg, (x0, y0), Plane(centre, e1, e2), DiskPattern(radius, 220.0), ss=16)
    ys, xs = np.mgrid[y0 : y0 + 60, x0 : x0 + 40].astype(float)
    wgt = img - 30.0
    rendered = np.array([(wgt * xs).sum() / wgt.sum(), (wgt * ys).sum() / wgt.sum()])
    np.testing.assert_allclose(rendered - uv, bias, atol=0.01)


def test_frame_marker_centroids_match_truth(small: SyntheticRig) -> None:
    # Noise-free, no blur: each marker's background-subtracted intensity centroid in a
    # window of the disk radius + 1.2 px (clear of the blade's leading edge, 2.3 px away)
    # equals the truth's area centroid within 0.01 px (measured 0.005 px), so
    # rendered - uv equals the truth's bias centroid - uv.
    st = small.state("750rpm-col8")
    frame = small.render_frame(st, 0, 5, noise=False, blur=False)
    t = frame.truth
    f = small.geometry.left.K[0][0]
    for side in ("left", "right"):
        img = getattr(frame, side)
        cents = getattr(t, f"centroid_{side}")
        uv = getattr(t, f"uv_{side}")
        vis = getattr(t, f"visible_{side}")
        assert vis.all()
        for j in range(len(t.marker_ids)):
            r_px = 22.0 * f / t.centre_rig_mm[j, 2] + 1.2
            c = window_centroid(img, cents[j], r_px, small.rig.blade_dn)
            np.testing.assert_allclose(c - uv[j], cents[j] - uv[j], atol=0.01)
        # Perspective and lens terms of the bias are each below 0.01 px here (and can
        # cancel at a marker); the 45 deg test above shows a large one.
        bias = np.hypot(*(cents - uv).T)
        assert bias.max() > 1e-4 and bias.max() < 0.01


def test_chessboard_corners_found_by_opencv(small: SyntheticRig) -> None:
    # Noise-free views, PSF sigma 1.2 px (a slightly defocused target, as the paper's
    # calibration uses); findChessboardCorners + cornerSubPix (17 x 17 window) land within
    # 0.05 px of the true projections (measured: 0.042 px at worst over 12 poses). With the
    # preset's sharper 0.6 px PSF cornerSubPix's own pixel-locking bias reaches 0.07 px on
    # axis-aligned boards although the rendering has converged (16 vs 32 samples a side
    # move corners by < 0.005 px).
    p = preset("small")
    rig = SyntheticRig(dataclasses.replace(p.rig, blur_sigma_px=1.2), p.rotor, p.flap, p.states)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-5)
    for index in (0, 3, 5):  # square on; axis-aligned near the edge; the most tilted
        left, right, truth = rig.render_calibration_pair(index, noise=False)
        for img, uv in ((left, truth.uv_left), (right, truth.uv_right)):
            ok, corners = cv2.findChessboardCorners(img, (9, 6))
            assert ok
            c = cv2.cornerSubPix(img, corners, (8, 8), (-1, -1), crit).reshape(-1, 2)
            if np.abs(c - uv).max() > np.abs(c[::-1] - uv).max():
                c = c[::-1]  # OpenCV may start from the other end of the board
            assert np.abs(c - uv).max() < 0.05


def test_circle_grid_centroids_match_truth(small: SyntheticRig) -> None:
    # Circle targets: rendered dark-disk centroids equal the truth's area centroids of the
    # projected circles within 0.01 px (noise-free, no blur, windows inside the white board).
    rig = small
    target: Target = rig.rig.target("acircles")
    r, t = rig.calibration_pose(2, "acircles")
    truth = rig.target_truth(target, r, t)
    left, _ = rig.render_target(target, r, t, blur=False)
    f = rig.geometry.left.K[0][0]
    rad_mm = 0.25 * math.sqrt(2) * target.pitch_mm
    for k in range(0, len(truth.object_points), 7):
        z = truth.points_rig[k, 2]
        r_px = rad_mm * f / z
        inv = 205.0 - left.astype(float)  # dark disks on a white board
        c = window_centroid(inv, truth.centroid_left[k], r_px + 3.0, 0.0)
        np.testing.assert_allclose(c, truth.centroid_left[k], atol=0.01)


def test_noise_follows_the_sensor_model(small: SyntheticRig) -> None:
    # In the sky, far from the rotor, noise sigma is sqrt(read^2 + DN * 255 / full_well);
    # over 10,000 pixels sigma is known to 1 %, quantisation adds 1/12 DN^2; allow 8 %.
    st = small.states[1]
    noisy = small.render_frame(st, 0, 0).left.astype(float)
    clean = small.render_frame(st, 0, 0, noise=False).left.astype(float)
    patch = (slice(10, 110), slice(10, 110))
    level = clean[patch].mean()
    expected = math.sqrt(small.rig.read_noise_dn**2 + level * 255.0 / small.rig.full_well_e + 1.0 / 12.0)
    assert (noisy[patch] - clean[patch]).std() == pytest.approx(expected, rel=0.08)


def test_underexposed_markers_and_glints(small: SyntheticRig) -> None:
    st = small.states[2]
    plain = small.render_frame(st, 1, 7, noise=False, blur=False)
    odd = small.render_frame(st, 1, 7, noise=False, blur=False, glints=3, underexposed=(4, 9))
    t = odd.truth
    assert list(np.nonzero(t.underexposed)[0] + 1) == [4, 9]
    for j in (3, 8):
        x, y = np.round(t.uv_left[j]).astype(int)
        # Contrast over the blade drops to underexposed_factor (0.3) of the normal one.
        assert odd.left[y, x] == pytest.approx(
            small.rig.blade_dn + 0.3 * (small.rig.marker_dn - small.rig.blade_dn), abs=1.5
        )
        assert plain.left[y, x] == pytest.approx(small.rig.marker_dn, abs=1.0)
    assert t.glints_left.shape == (3, 2) and t.glints_right.shape == (3, 2)
    for gx, gy in np.round(t.glints_left).astype(int):
        if 0 <= gx < 1024 and 0 <= gy < 1024:
            assert int(odd.left[gy, gx]) > int(plain.left[gy, gx]) + 20


def test_same_seed_same_bytes_other_seed_other_noise() -> None:
    a = SyntheticRig.from_preset("small", seed=3)
    b = SyntheticRig.from_preset("small", seed=3)
    c = SyntheticRig.from_preset("small", seed=4)
    st = a.states[3]
    fa, fb, fc = (r.render_frame(st, 1, 2, glints=1) for r in (a, b, c))
    assert fa.left.tobytes() == fb.left.tobytes() and fa.right.tobytes() == fb.right.tobytes()
    assert fa.left.tobytes() != fc.left.tobytes()


@pytest.mark.parametrize("tilt_deg", [45.0, 65.0])
def test_jacobian_edge_test_renders_oblique_disks_exactly(small: SyntheticRig, tilt_deg: float) -> None:
    # The zoo rigs' edge test ("jacobian") sub-samples every pixel an edge may cross, also
    # where foreshortening stretches the plane: a 100 mm disk tilted 45 or 65 deg renders
    # with its analytic area centroid within 0.003 px (measured 0.0008, 0.0011). The
    # presets' "pinhole" test misses some of those pixels: at 65 deg its error is ten
    # times larger (measured 0.011 px; 0.023 px at 75 deg), as this test shows.
    cam = small.geometry.left
    centre = np.array([450.0, -380.0, 5000.0])
    tilt = math.radians(tilt_deg)
    e1 = np.array([math.cos(tilt), 0.0, math.sin(tilt)])
    e2 = np.array([0.0, 1.0, 0.0])
    a = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    outline = centre + 100.0 * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    truth, _ = polygon_centroid(project_points(outline, cam))
    uv = project_points(centre[None], cam)[0]
    x0, y0 = int(uv[0]) - 20, int(uv[1]) - 30
    bg = np.full((60, 40), 30.0)
    ys, xs = np.mgrid[y0 : y0 + 60, x0 : x0 + 40].astype(float)
    err = {}
    for edges in ("pinhole", "jacobian"):
        img = render_plane(
            cam, bg, (x0, y0), Plane(centre, e1, e2), DiskPattern(100.0, 220.0), ss=16, edges=edges
        )
        wgt = img - 30.0
        err[edges] = float(np.hypot(*(np.array([(wgt * xs).sum(), (wgt * ys).sum()]) / wgt.sum() - truth)))
    assert err["jacobian"] < 0.003
    if tilt_deg > 60:
        assert err["pinhole"] > 3 * err["jacobian"]
