"""Rectification, matching and triangulation on rigs of every shape, from exact projections.

Each rig is built by hand (no rendering): a left camera at the origin and a right camera
placed and turned as the shape says. A blade of 17 markers 90 mm apart at about 5 m is
projected into both cameras; the epipolar frame must give every pair a positive disparity
and the same epipolar line (to 1e-6 px), matching must pair them in order, and both
triangulations must give the points back (to 1e-6 mm). Nothing here may depend on which
way the baseline runs or which camera is on which side.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flapscope.formats import Calibration, CameraModel
from flapscope.vision.measure import StereoRig, triangulate_pairs
from flapscope.vision.stereo import MatchOptions, match_markers

K = np.array([[1800.0, 0.0, 799.5], [0.0, 1800.0, 699.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.12, 0.05, 0.0003, -0.0002, 0.0])


def _rot(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    return np.asarray(cv2.Rodrigues(np.radians(deg) * np.asarray(axis, dtype=np.float64))[0])


def _calibration(centre_right: np.ndarray, r_right_from_left: np.ndarray) -> Calibration:
    """X_right = R X_left + T for a right camera at ``centre_right`` (left frame) turned by R."""
    t = -r_right_from_left @ centre_right
    cam = CameraModel.from_arrays(K, DIST)
    return Calibration(
        image_size=(1600, 1400),
        left=cam,
        right=cam,
        R=tuple(tuple(float(v) for v in row) for row in r_right_from_left),  # type: ignore[arg-type]
        T=(float(t[0]), float(t[1]), float(t[2])),
    )


SHAPES = {
    # name: (right camera centre in the left frame (mm), rotation X_right = R X_left)
    "side-by-side, axes crossing at the rotor": (np.array([1400.0, 0.0, 0.0]), _rot((0, 1, 0), -16.0)),
    "parallel axes": (np.array([1400.0, 0.0, 0.0]), np.eye(3)),
    "right camera toed in alone, axes crossing at 2x": (np.array([950.0, 0.0, 0.0]), _rot((0, 1, 0), -5.4)),
    "left and right swapped": (np.array([-1400.0, 0.0, 0.0]), _rot((0, 1, 0), 16.0)),
    "vertical baseline, right camera below": (np.array([0.0, 1400.0, 0.0]), _rot((1, 0, 0), 16.0)),
    "vertical baseline, right camera above": (np.array([0.0, -1400.0, 0.0]), _rot((1, 0, 0), -16.0)),
    "diagonal baseline": (np.array([1000.0, 1000.0, 100.0]), _rot((1, -1, 0), 10.0)),
}


def _blade(angle_deg: float) -> np.ndarray:
    """(17, 3) mm: markers 90 mm apart from 600 mm, blade at ``angle_deg`` in a plane 5 m away."""
    t = np.radians(angle_deg)
    r = 600.0 + 90.0 * np.arange(17)
    return np.stack([r * np.cos(t), r * np.sin(t) - 300.0, 5000.0 + 0.02 * r], axis=1) - [700.0, 0.0, 0.0]


@pytest.mark.parametrize("shape", list(SHAPES))
@pytest.mark.parametrize("angle_deg", [0.0, 35.0, 90.0])
def test_every_rig_shape_pairs_and_triangulates(shape: str, angle_deg: float) -> None:
    calibration = _calibration(*SHAPES[shape])
    rig = StereoRig.from_calibration(calibration)
    rect = rig.rectification
    pts = _blade(angle_deg)
    ul, ur = rig.left.project(pts), rig.right.project(pts)
    el, er = rect.epipolar_left(ul), rect.epipolar_right(ur)
    d = el[:, 0] - er[:, 0]
    assert np.all(d > 0), f"{shape}: disparities {d.min():.1f}..{d.max():.1f}"
    assert np.abs(el[:, 1] - er[:, 1]).max() < 1e-6
    # The disparity gives the rectified depth back: f B / d.
    z_rect = (pts @ rect.R1.T)[:, 2]
    assert np.allclose(rect.depth_mm(d), z_rect, rtol=1e-9)
    perm = np.random.default_rng(4).permutation(17)
    m = match_markers(el, er[perm], camera=rect.epipolar_camera, options=MatchOptions(pitch_mm=90.0))
    assert m.left.size == 17 and np.array_equal(perm[m.right], m.left), f"{shape}: wrong pairs"
    sig = np.full((17, 2), 0.02)
    for method in ("points", "q"):
        xyz, res, _cov = triangulate_pairs(ul, ur, sig, rig, method)  # type: ignore[arg-type]
        assert np.abs(xyz - pts).max() < 1e-6, f"{shape}, {method}: {np.abs(xyz - pts).max():.2e} mm"
        assert res.max() < 1e-6


def test_epipolar_camera_gives_the_layout_spacing() -> None:
    """The matcher's own 3D model of an alignment keeps distances: 90 mm spacing on every shape."""
    for shape, (c, r) in SHAPES.items():
        rig = StereoRig.from_calibration(_calibration(c, r))
        rect = rig.rectification
        pts = _blade(20.0)
        el = rect.epipolar_left(rig.left.project(pts))
        er = rect.epipolar_right(rig.right.project(pts))
        model = rect.epipolar_camera.points_mm(el, el[:, 0] - er[:, 0])
        spacing = np.linalg.norm(np.diff(model, axis=0), axis=1)
        assert np.allclose(spacing, np.linalg.norm(np.diff(pts, axis=0), axis=1), rtol=1e-9), shape
