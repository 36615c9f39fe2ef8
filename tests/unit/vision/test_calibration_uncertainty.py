"""The calibration's covariance carried into triangulated points: the Jacobian against
differences of triangulate_points itself, the covariance against a Monte Carlo over
calibrations drawn from the calibration's covariance."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from support.calib_truth import STRONG_DISTORTION, ProjectedRig

from flapscope.formats import Calibration
from flapscope.formats.models import ParameterCovariance
from flapscope.vision.calibration import calibrate_stereo
from flapscope.vision.calibration_uncertainty import (
    calibration_point_covariance,
    parameter_vector,
    point_parameter_jacobian,
    with_parameters,
)
from flapscope.vision.triangulate import triangulate_points

RIGS = {
    "mild": ProjectedRig(),
    "strong": ProjectedRig(D_left=STRONG_DISTORTION, D_right=(-0.24, 0.09, -0.0004, 0.0002, -0.015)),
}


@pytest.fixture(scope="module", params=sorted(RIGS))
def solved(request: pytest.FixtureRequest) -> Calibration:
    """A calibration with its covariance, bundle-adjusted from 10 projected pairs."""
    rig = RIGS[request.param]
    return calibrate_stereo(rig.pairs(10, seed=7), rig.size).calibration


def blade(
    cal: Calibration, *, noise_px: float = 0.05, seed: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """17 marker centres (N, 2) px in each image: points about 100 mm apart along a line
    3.9 to 4.5 m deep across the field both cameras see, projected through ``cal`` with
    noise_px of noise."""
    s = np.linspace(0.0, 1.0, 17)[:, None]
    X = np.array([350.0, -500.0, 3900.0]) + s * np.array([1450.0, 900.0, 600.0])
    rng = np.random.default_rng(seed)
    zero = np.zeros(3)
    ul = cv2.projectPoints(X, zero, zero, cal.left.K_array, cal.left.dist_array)[0].reshape(-1, 2)
    rvec = cv2.Rodrigues(cal.R_array)[0]
    ur = cv2.projectPoints(X, rvec, cal.T_array, cal.right.K_array, cal.right.dist_array)[0].reshape(-1, 2)
    for uv in (ul, ur):
        assert ((uv > 20) & (uv < 2028)).all()
    return ul + rng.normal(0, noise_px, ul.shape), ur + rng.normal(0, noise_px, ur.shape)


@pytest.mark.parametrize(
    ("sigma_px", "noise_px", "bound"), [(None, 0.0, 1e-4), (None, 0.05, 1e-2), ((0.02, 0.05), 0.05, 1e-2)]
)
def test_the_point_jacobian_is_the_derivative_of_triangulate_points(
    solved: Calibration, sigma_px: tuple[float, float] | None, noise_px: float, bound: float
) -> None:
    """Each column of dX/dp against central differences of triangulate_points (5
    Gauss-Newton steps) with that parameter moved by one standard deviation either way,
    as a fraction of the column's largest entry. Centres that the calibration fits
    exactly: measured 5e-7 (the differences' own error), bound 1e-4. With 0.05 px of
    noise on the centres the linearisation drops a term of the order of the residual:
    measured 1.0e-3 (equal weights) and 3.8e-3 (sigma_px 0.02 left, 0.05 right), bound
    1e-2."""
    ul, ur = blade(solved, noise_px=noise_px)
    cov = solved.covariance
    assert cov is not None
    sig = None if sigma_px is None else np.tile(sigma_px, (len(ul), 1))
    jac = point_parameter_jacobian(ul, ur, solved, cov.parameters, sigma_px=sig)
    p0 = parameter_vector(solved, cov.parameters)
    std = np.sqrt(np.diag(cov.array))
    worst = 0.0
    for i, name in enumerate(cov.parameters):
        moved = []
        for sign in (1.0, -1.0):
            cal = with_parameters(solved, {name: p0[i] + sign * std[i]})
            moved.append(triangulate_points(ul, ur, cal, sigma_px=sig, iterations=5).xyz)
        numeric = (moved[0] - moved[1]) / (2 * std[i])
        scale = np.abs(jac[:, :, i]).max()
        worst = max(worst, float(np.abs(numeric - jac[:, :, i]).max() / scale))
    assert worst < bound, worst


def test_point_covariance_matches_a_monte_carlo_over_calibrations(solved: Calibration) -> None:
    """2000 calibrations drawn from N(p, Sigma_p) (all 24 rig parameters), the same 17
    centres triangulated with each: each point's std along x, y and z from
    calibration_point_covariance against the Monte Carlo's. Measured: within 2.2 % (mild
    distortion) and 2.9 % (strong) of it, about the Monte Carlo's own sampling error on
    a std (1.6 %); bound 15 %. (The calibration's share of a point's std here: 0.5 to
    0.7 mm on each axis at 4 m.)"""
    ul, ur = blade(solved)
    cov = solved.covariance
    assert cov is not None
    linear = calibration_point_covariance(ul, ur, solved)
    rng = np.random.default_rng(11)
    draws = rng.multivariate_normal(parameter_vector(solved, cov.parameters), cov.array, size=2000)
    xs = np.array(
        [
            triangulate_points(ul, ur, with_parameters(solved, dict(zip(cov.parameters, d, strict=True)))).xyz
            for d in draws
        ]
    )
    dev = xs - xs.mean(axis=0)
    mc = np.einsum("sni,snj->nij", dev, dev) / (len(draws) - 1)
    ratio = np.sqrt(np.einsum("nii->ni", linear) / np.einsum("nii->ni", mc))
    assert np.all(np.abs(ratio - 1.0) < 0.15), ratio


def test_a_covariance_over_some_parameters_counts_only_those(solved: Calibration) -> None:
    """A covariance of T alone gives J_T Sigma_T J_T'; the full covariance gives at least
    as much in every direction (it adds the other parameters' share, up to their
    correlation with T)."""
    ul, ur = blade(solved)
    cov = solved.covariance
    assert cov is not None
    idx = [cov.parameters.index(n) for n in ("T.x", "T.y", "T.z")]
    sub = cov.array[np.ix_(idx, idx)]
    only_t = ParameterCovariance(("T.x", "T.y", "T.z"), tuple(tuple(float(v) for v in r) for r in sub))
    got = calibration_point_covariance(ul, ur, solved, covariance=only_t)
    jac = point_parameter_jacobian(ul, ur, solved, ("T.x", "T.y", "T.z"))
    np.testing.assert_allclose(got, jac @ sub @ jac.transpose(0, 2, 1), rtol=1e-10, atol=1e-12)
    assert got.shape == (17, 3, 3)


def test_a_calibration_without_covariance_is_refused(solved: Calibration) -> None:
    ul, ur = blade(solved)
    bare = with_parameters(solved, {})
    assert bare.covariance is None
    with pytest.raises(ValueError, match="the calibration has no covariance"):
        calibration_point_covariance(ul, ur, bare)
    assert calibration_point_covariance(ul[:0], ur[:0], solved).shape == (0, 3, 3)
    bad = ParameterCovariance(("left.skew",), ((1.0,),))
    with pytest.raises(ValueError, match=r"unknown calibration parameter 'left\.skew'"):
        calibration_point_covariance(ul, ur, solved, covariance=bad)
