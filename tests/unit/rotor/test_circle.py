"""Plane and circle fits of one marker: exact on exact data, typed failures on degenerate data."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.rotor.circle import fit_circle, fit_marker_axis, fit_plane
from flapscope.rotor.errors import FitError


def test_circle_exact_and_scale_invariant() -> None:
    t = np.radians(np.arange(0, 360, 20.0))
    for centre, radius in (((3.0, -2.0), 1.5), ((1.0e4, 2.0e4), 2040.0), ((0.0, 0.0), 1e-3)):
        xy = np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])
        c = fit_circle(xy)
        # Centring and scaling keep the fit exact to rounding whatever the offset and size.
        assert np.allclose(c.center, centre, rtol=0, atol=1e-9 * max(radius, 1.0) + 1e-12 * 2e4)
        assert c.radius == pytest.approx(radius, rel=1e-10)
        assert c.arc_deg == pytest.approx(340.0, abs=1e-9)


def test_circle_noisy_geometric_refinement() -> None:
    rng = np.random.default_rng(3)
    t = np.radians(np.arange(0, 360, 20.0))
    xy = np.column_stack([2040 * np.cos(t), 2040 * np.sin(t)]) + 0.3 * rng.standard_normal((18, 2))
    c = fit_circle(xy)
    # 0.3 mm noise on 18 points: centre and radius uncertain to about 0.3/sqrt(9) = 0.1 mm.
    assert np.hypot(*c.center) < 0.4 and abs(c.radius - 2040) < 0.4
    assert 0.15 < c.rms < 0.45


def test_circle_failures_are_typed() -> None:
    with pytest.raises(FitError, match="too_few_points") as e1:
        fit_circle([[0, 0], [1, 1]])
    assert e1.value.reason == "too_few_points"
    line = np.column_stack([np.arange(10.0), 2 * np.arange(10.0) + 1])
    with pytest.raises(FitError) as e2:
        fit_circle(line)
    assert e2.value.reason == "degenerate"
    t = np.radians(np.linspace(0, 40, 10))
    with pytest.raises(FitError, match=r"span 40\.0 deg") as e3:
        fit_circle(np.column_stack([np.cos(t), np.sin(t)]))
    assert e3.value.reason == "short_arc"


def test_plane_failures() -> None:
    with pytest.raises(FitError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))
    with pytest.raises(FitError, match="collinear"):
        fit_plane(np.outer(np.arange(5.0), [1.0, 2.0, 3.0]))


def test_marker_axis_exact_and_oriented_up() -> None:
    t = np.radians(np.arange(0, 360, 20.0))
    axis = np.array([0.02, -0.01, -1.0]) / np.linalg.norm([0.02, -0.01, -1.0])
    e1 = np.cross(axis, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    centre = np.array([30.0, -20.0, 5000.0])
    pts = centre + 1500 * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))
    ma = fit_marker_axis(pts, marker_id=7)
    # The normal is flipped to point up (+z of the rig), whatever the points' orientation.
    assert np.allclose(ma.direction, -axis, atol=1e-12)
    assert np.allclose(ma.point_mm, centre, atol=1e-8)
    assert ma.radius_mm == pytest.approx(1500.0, rel=1e-12)
    assert ma.rms_mm < 1e-8 and ma.n_points == 18
    with pytest.raises(FitError, match="marker 7: 3 positions"):
        fit_marker_axis(pts[:3], marker_id=7)
