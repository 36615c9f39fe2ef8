"""Perspective bias of projected disk centres: exact maths, the rig's truth, what correction buys."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.synth.zoo import rig_names, zoo_rig
from flapscope.vision.bias import centre_bias, correct_bias, polygon_centroids, projected_disk_centroids
from flapscope.vision.disks import Camera, disk_boundaries
from flapscope.vision.markers import detect_markers

K = np.array([[2200.0, 0.0, 1023.5], [0.0, 2200.0, 1023.5], [0.0, 0.0, 1.0]])


def _cams(rig: SyntheticRig) -> dict[str, Camera]:
    cal = rig.calibration
    return {
        "left": Camera(cal.left.K_array, cal.left.dist_array, np.eye(3), np.zeros(3)),
        "right": Camera(cal.right.K_array, cal.right.dist_array, cal.R_array, cal.T_array),
    }


def test_polygon_centroid_of_a_square() -> None:
    sq = np.array([[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]])
    assert np.allclose(polygon_centroids(sq), [[1.0, 1.0]])


def test_no_bias_for_a_disk_parallel_to_the_image_plane() -> None:
    """Without distortion a fronto-parallel circle images to a circle centred on its centre's image
    (to rounding: 1e-8 px, the extrapolation's (4 c_n - c_n/2) / 3 adding up the two polygons')."""
    cam = Camera(K, np.zeros(5), np.eye(3), np.zeros(3))
    centres = np.array([[0.0, 0.0, 5000.0], [2000.0, -1500.0, 5000.0]])
    b = centre_bias(cam, centres, np.array([0.0, 0.0, -1.0]), 44.0)
    assert np.abs(b).max() < 1e-8


@pytest.mark.parametrize("preset", ["paper", "small"])
def test_the_extrapolated_32_point_rim_is_the_dense_rims_centroid(preset: str) -> None:
    """The default rim (32 points, Richardson-extrapolated from the 32- and 16-gons) against a
    4096-point rim on every marker of two frames of each preset's rig: within 2e-6 px
    (measured 1.0e-6 paper, 0.7e-6 small; the 32-gon alone errs by 7e-5, the 128-gon by 5e-6),
    a hundred-thousandth of the 0.02 px we aim for. Odd or tiny n are refused."""
    rig = SyntheticRig.from_preset(preset, seed=0)
    worst = 0.0
    for az in (0, 9):
        tr = rig.frame_truth(rig.states[3], 0, az)
        for cam in _cams(rig).values():
            got = projected_disk_centroids(cam, tr.centre_rig_mm, tr.normal_rig, tr.diameter_mm)
            dense = projected_disk_centroids(cam, tr.centre_rig_mm, tr.normal_rig, tr.diameter_mm, n=4096)
            worst = max(worst, float(np.abs(got - dense).max()))
    assert worst < 2e-6, f"{preset}: 32-point rim {worst:.2e} px off the dense rim"
    with pytest.raises(ValueError, match="even number"):
        projected_disk_centroids(_cams(rig)["left"], tr.centre_rig_mm, tr.normal_rig, 44.0, n=31)


@pytest.mark.parametrize("name", rig_names())
def test_the_extrapolated_rim_holds_on_every_rig_of_the_zoo(name: str) -> None:
    """The same check on every zoo rig at full size (oblique views, rigs from above, crossed and
    swapped cameras): within 5e-6 px of a 4096-point rim (measured 0.25e-6 parallel to 3.3e-6
    oblique), and never worse than the 128-gon without extrapolation that it replaced."""
    rig = zoo_rig(name, "paper")
    worst = old = 0.0
    for az in (0, 5, 9, 13):
        tr = rig.frame_truth(rig.states[min(3, len(rig.states) - 1)], 0, az)
        for cam in _cams(rig).values():
            args = (cam, tr.centre_rig_mm, tr.normal_rig, tr.diameter_mm)
            dense = projected_disk_centroids(*args, n=4096)
            worst = max(worst, float(np.abs(projected_disk_centroids(*args) - dense).max()))
            rims = disk_boundaries(tr.centre_rig_mm, tr.normal_rig, tr.diameter_mm, n=128)
            plain = polygon_centroids(cam.project(rims.reshape(-1, 3)).reshape(-1, 128, 2))
            old = max(old, float(np.abs(plain - dense).max()))
    assert worst < 5e-6, f"{name}: 32-point rim {worst:.2e} px off the dense rim"
    assert worst <= old, f"{name}: {worst:.2e} px, the plain 128-gon {old:.2e} px"


def test_bias_of_a_tilted_disk_grows_with_size_squared() -> None:
    """The ellipse-centre offset scales as (radius / depth)^2: doubling the disk quadruples it."""
    cam = Camera(K, np.zeros(5), np.eye(3), np.zeros(3))
    c = np.array([[1500.0, 800.0, 5000.0]])
    n = np.array([0.3, 0.2, -1.0])
    b44 = np.hypot(*centre_bias(cam, c, n, 44.0)[0])
    b88 = np.hypot(*centre_bias(cam, c, n, 88.0)[0])
    assert 1e-3 < b44 < 0.1, f"bias of a 44 mm disk at 5 m, 17 deg tilt: {b44:.4f} px"
    assert b88 / b44 == pytest.approx(4.0, rel=1e-3)


def test_bias_matches_the_rigs_truth() -> None:
    """The rig's truth holds both the area centroid and the projected centre: their difference is our bias."""
    rig = SyntheticRig.from_preset("paper", seed=0)
    cams = _cams(rig)
    worst = 0.0
    for az in (0, 4, 11):
        tr = rig.frame_truth(rig.states[3], 0, az)
        for side, cam in cams.items():
            b = centre_bias(cam, tr.centre_rig_mm, tr.normal_rig, tr.diameter_mm)
            ref = getattr(tr, f"centroid_{side}") - getattr(tr, f"uv_{side}")
            worst = max(worst, float(np.abs(b - ref).max()))
    assert worst < 1e-4, f"bias differs from the rig's truth by {worst:.2e} px"


def test_correcting_detected_centres_removes_the_bias() -> None:
    """Detected centres against the projected true centres, before and after correction (paper preset)."""
    rig = SyntheticRig.from_preset("paper", seed=0)
    cams = _cams(rig)
    fr = rig.render_frame(rig.states[3], 0, 4)
    before, after, size = [], [], []
    for side, cam in cams.items():
        det = detect_markers(getattr(fr, side))
        uv = getattr(fr.truth, f"uv_{side}")
        d = np.hypot(*(det.centres[:, None, :] - uv[None, :, :]).transpose(2, 0, 1))
        j = d.argmin(axis=1)
        fixed = correct_bias(det.centres, cam, fr.truth.centre_rig_mm[j], fr.truth.normal_rig[j], 44.0)
        before.append(det.centres - uv[j])
        after.append(fixed - uv[j])
        size.append(centre_bias(cam, fr.truth.centre_rig_mm, fr.truth.normal_rig, 44.0))
    rb = float(np.sqrt(np.mean(np.sum(np.concatenate(before) ** 2, axis=1))))
    ra = float(np.sqrt(np.mean(np.sum(np.concatenate(after) ** 2, axis=1))))
    mb = float(np.abs(np.concatenate(size)).max())
    msg = f"centre RMS against the projected centre: {rb:.4f} px before, {ra:.4f} px after (largest bias {mb:.4f} px)"
    assert ra <= 0.02, msg
    assert ra < rb, msg
