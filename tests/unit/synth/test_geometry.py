"""The rig's cameras and hub frame against their definitions (formats.md conventions)."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.synth.geometry import distort_normalized, project_points, undistort_normalized


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return SyntheticRig.from_preset("paper", seed=0)


def test_undistortion_inverts_opencv_distortion(rig: SyntheticRig) -> None:
    # Newton's method is exact to rounding: 1e-12 in normalised units is 2e-9 px.
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.55, 0.55, 5000)
    y = rng.uniform(-0.55, 0.55, 5000)
    for cam in (rig.geometry.left, rig.geometry.right):
        xd, yd = distort_normalized(x, y, cam.dist_array)
        xu, yu = undistort_normalized(xd, yd, cam.dist_array)
        np.testing.assert_allclose(xu, x, atol=1e-12)
        np.testing.assert_allclose(yu, y, atol=1e-12)
        # ...and our distortion is OpenCV's: projectPoints of (x, y, 1) gives K (xd, yd, 1).
        uv = project_points(np.column_stack([x, y, np.ones_like(x)]), cam)
        k = cam.K_array
        np.testing.assert_allclose(uv[:, 0], k[0, 0] * xd + k[0, 2], atol=1e-9)
        np.testing.assert_allclose(uv[:, 1], k[1, 1] * yd + k[1, 2], atol=1e-9)


def test_stereo_extrinsics_follow_stereo_calibrate(rig: SyntheticRig) -> None:
    cal = rig.calibration
    r, t = cal.R_array, cal.T_array
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    # The baseline is the preset's 1400 mm; toe-in turns the right camera about y.
    assert cal.baseline_mm == pytest.approx(1400.0, abs=1e-9)
    # A base-frame point seen by both cameras: X_right = R X_left + T.
    p_base = np.array([120.0, -340.0, 5000.0])
    rl, cl = rig.geometry.base_to_left
    rr, cr = rig.geometry.base_to_right
    np.testing.assert_allclose(rr @ (p_base - cr), r @ (rl @ (p_base - cl)) + t, atol=1e-9)
    assert cal.image_size == (2048, 2048)
    # The field: 4.6 m across at 5 m.
    assert cal.left.K[0][0] == pytest.approx(2048 / 2 / (2300 / 5000), rel=1e-3)


def test_hub_frame_convention(rig: SyntheticRig) -> None:
    r, t = rig.hub_to_rig
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    # Z (the shaft) points up, away from the cameras that look up: along +z of the rig.
    z_rig = r[:, 2]
    assert z_rig[2] > 0.98
    # The shaft is tilted from the base vertical by the rotor's 1.4 deg.
    m, _ = rig.geometry.hub_to_base
    assert np.degrees(np.arccos(m[2, 2])) == pytest.approx(rig.rotor.shaft_tilt_deg, abs=1e-9)
    # The hub origin is about 5 m in front of the cameras.
    assert 4900.0 < np.linalg.norm(t) < 5200.0
