"""Triangulation by the reprojection matrix Q and by undistorted points, against exact projections.

Rendering-free: the rig's true 3D centres are projected through the true calibration
(exact image positions), then perturbed with known Gaussian noise; the end-to-end error on
rendered frames is in test_measure.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.measure import StereoRig
from flapscope.vision.triangulate import triangulate_points, triangulate_q


@pytest.fixture(scope="module")
def scene() -> tuple[StereoRig, np.ndarray, np.ndarray, np.ndarray]:
    rig = SyntheticRig.from_preset("paper", seed=0)
    sr = StereoRig.from_calibration(rig.calibration)
    pts = np.concatenate([rig.frame_truth(rig.states[5], 0, az).centre_rig_mm for az in (0, 6, 12)])
    return sr, pts, sr.left.project(pts), sr.right.project(pts)


def _q(
    sr: StereoRig, ul: np.ndarray, ur: np.ndarray, sigma: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    r = sr.rectification
    return triangulate_q(r.rectify_left(ul), r.rectify_right(ur), r.Q, r.R1, sigma_px=sigma)


def test_both_methods_exact_on_exact_projections(scene: tuple) -> None:
    sr, pts, ul, ur = scene
    tri = triangulate_points(ul, ur, sr.calibration)
    xq, _ = _q(sr, ul, ur)
    e_gn = np.abs(tri.xyz - pts).max()
    e_q = np.abs(xq - pts).max()
    assert e_gn < 1e-6 and e_q < 1e-6, f"Gauss-Newton {e_gn:.1e} mm, Q {e_q:.1e} mm"
    assert tri.residual_px.max() < 1e-6


def test_noise_propagates_as_the_covariance_says(scene: tuple) -> None:
    """With 0.02 px Gaussian noise on every centre coordinate (the detector's level), the
    scatter of 200 repeats matches the propagated covariance, for both methods."""
    sr, pts, ul, ur = scene
    rng = np.random.default_rng(3)
    sigma = 0.02
    gn, q = [], []
    for _ in range(200):
        nl = ul + rng.normal(0.0, sigma, ul.shape)
        nr = ur + rng.normal(0.0, sigma, ur.shape)
        gn.append(triangulate_points(nl, nr, sr.calibration, sigma_px=sigma).xyz)
        q.append(_q(sr, nl, nr)[0])
    cov_gn = triangulate_points(ul, ur, sr.calibration, sigma_px=sigma).cov_mm2
    cov_q = _q(sr, ul, ur, sigma)[1]
    for name, runs, cov in (("gauss-newton", np.array(gn), cov_gn), ("Q", np.array(q), cov_q)):
        err = runs - pts[None]
        observed = np.mean(np.sum(err**2, axis=2))
        predicted = np.mean(np.trace(cov, axis1=1, axis2=2))
        assert 0.8 < observed / predicted < 1.25, (
            f"{name}: observed {observed:.2e}, predicted {predicted:.2e} mm^2"
        )
        # Z^2 sigma_d / (f B) = 5000^2 * 0.028 / (2226 * 1400) = 0.22 mm: depth is the weak axis.
        depth = np.sqrt(np.mean(err[..., 2] ** 2))
        assert depth < 0.3, f"{name}: depth scatter {depth:.3f} mm at 0.02 px"
    # Both solve the same geometry: on the same noisy centres they agree to a few hundredths of a mm.
    diff = np.abs(np.array(gn) - np.array(q))
    assert np.sqrt(np.mean(diff**2)) < 0.03, f"Q against Gauss-Newton: RMS {np.sqrt(np.mean(diff**2)):.4f} mm"


def test_residual_reports_inconsistent_pairs(scene: tuple) -> None:
    sr, _, ul, ur = scene
    bad = ur.copy()
    bad[0, 1] += 2.0  # 2 px off the epipolar line
    tri = triangulate_points(ul, bad, sr.calibration)
    assert tri.residual_px[0] > 0.4 and tri.residual_px[1:].max() < 1e-6


def test_empty_input() -> None:
    rig = SyntheticRig.from_preset("paper", seed=0)
    tri = triangulate_points(np.zeros((0, 2)), np.zeros((0, 2)), rig.calibration)
    assert tri.xyz.shape == (0, 3) and tri.cov_mm2.shape == (0, 3, 3)
