"""Truth consistency: frames, projections and flap agree with the geometry that made them."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.synth.geometry import project_points


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return SyntheticRig.from_preset("paper", seed=0)


@pytest.mark.parametrize(
    ("label", "rev", "az"), [("750rpm-col8.5", 3, 0), ("750rpm-col4-down-cyc1.5", 7, 11)]
)
def test_frame_truth_is_consistent(rig: SyntheticRig, label: str, rev: int, az: int) -> None:
    st = rig.state(label)
    t = rig.frame_truth(st, rev, az)
    r, tr = rig.hub_to_rig
    # Rig and hub centres are the same points (to rounding, 1e-9 mm).
    np.testing.assert_allclose(t.centre_hub_mm @ r.T + tr, t.centre_rig_mm, atol=1e-9)
    # uv are the projections of the centres through the true calibration.
    cal = rig.calibration
    np.testing.assert_allclose(project_points(t.centre_rig_mm, cal.left), t.uv_left, atol=1e-9)
    right = t.centre_rig_mm @ cal.R_array.T + cal.T_array
    np.testing.assert_allclose(project_points(right, cal.right), t.uv_right, atol=1e-9)
    # Normals are unit and face the cameras below; the area centroids are near the centres.
    np.testing.assert_allclose(np.linalg.norm(t.normal_rig, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", t.normal_rig, t.centre_rig_mm) < 0)
    assert np.abs(t.centroid_left - t.uv_left).max() < 0.05
    # Flap is hub Z minus the reference model's hub Z at the same marker.
    ref = rig.frame_truth(rig.reference, 0, az)
    z_ref = (
        rig.flap.reference_tip_mm * rig.marker_arc / (rig.flap.tuning_radius_mm - rig.rotor.hinge_offset_mm)
    )
    np.testing.assert_allclose(t.flap_mm, t.centre_hub_mm[:, 2] - z_ref, atol=1e-9)
    # The frame departs from the model only by its revolution's scatter (a few mm at most).
    assert np.abs(t.flap_mm - rig.true_flap_mm(st, az)).max() < 6.0
    assert ref.flap_mm.shape == (17,)


def test_azimuth_and_rotation_follow_the_hub_convention(rig: SyntheticRig) -> None:
    ref = rig.reference
    # Azimuth 0: the marked blade lies along hub +X; ccw seen from +Z: 20 deg later it is
    # at +Y. Radii: markers keep their layout distance from the shaft (flat blade).
    t0 = rig.frame_truth(ref, 0, 0)
    t1 = rig.frame_truth(ref, 0, 1)
    angle0 = np.degrees(np.arctan2(t0.centre_hub_mm[:, 1], t0.centre_hub_mm[:, 0]))
    angle1 = np.degrees(np.arctan2(t1.centre_hub_mm[:, 1], t1.centre_hub_mm[:, 0]))
    # Trigger jitter (0.02 deg) and lag scatter (0.01 deg) blur the azimuth slightly.
    np.testing.assert_allclose(angle0, 0.0, atol=0.1)
    np.testing.assert_allclose(angle1, 20.0, atol=0.1)
    r = np.hypot(t0.centre_hub_mm[:, 0], t0.centre_hub_mm[:, 1])
    np.testing.assert_allclose(r, rig.marker_radii, atol=0.01)


def test_calibration_truth_projects_the_target(rig: SyntheticRig) -> None:
    truth = rig.calibration_truth(4)
    assert truth.visible
    assert truth.object_points.shape == (54, 3)
    np.testing.assert_allclose(truth.object_points[1] - truth.object_points[0], [180.0, 0.0, 0.0])
    np.testing.assert_allclose(truth.object_points @ truth.rotation.T + truth.translation, truth.points_rig)
    np.testing.assert_allclose(
        project_points(truth.points_rig, rig.calibration.left), truth.uv_left, atol=1e-9
    )
    # Poses are distinct and at about 5 m.
    ts = np.array([rig.calibration_pose(i)[1] for i in range(6)])
    assert np.all((ts[:, 2] > 4300) & (ts[:, 2] < 5800))
    assert len({tuple(np.round(t)) for t in ts}) == 6


def test_reference_defines_the_true_hub_frame(rig: SyntheticRig) -> None:
    # The method (METHOD.md step 5) fits each marker's circle over a reference revolution:
    # its normal is the shaft axis and its centre lies on it; heights extrapolate to the
    # hinge radius at the origin. On the noise-free reference this recovers hub_to_rig.
    from flapscope.synth.blade import surface_frames

    r_h, t_h = rig.hub_to_rig
    pts = np.array(
        [
            surface_frames(rig.rotor, rig.basis, rig.model_shape(rig.reference, a), rig.marker_arc).point
            for a in range(18)
        ]
    )  # (18, 17, 3) hub frame
    rig_pts = pts @ r_h.T + t_h
    for j in (0, 8, 16):
        p = rig_pts[:, j]
        centroid = p.mean(axis=0)
        normal = np.linalg.svd(p - centroid)[2][2]
        normal *= np.sign(normal @ r_h[:, 2])
        np.testing.assert_allclose(normal, r_h[:, 2], atol=1e-12)
        # The circle's centre is the centroid of 18 equally spaced points: on the axis.
        hub = r_h.T @ (centroid - t_h)
        np.testing.assert_allclose(hub[:2], 0.0, atol=1e-9)
    # Z against r is linear in the reference, so any polynomial meets 0 at the hinge.
    z = pts[0, :, 2]
    fit = np.polyfit(rig.marker_radii, z, 1)
    assert np.polyval(fit, rig.rotor.hinge_offset_mm) == pytest.approx(0.0, abs=1e-9)


def test_clockwise_rotors_turn_the_other_way() -> None:
    import dataclasses

    from flapscope.synth import RotorConfig

    cw = SyntheticRig(rotor=dataclasses.replace(RotorConfig(), rotation="cw"))
    assert cw.campaign.rotor.rotation == "cw"
    t1 = cw.frame_truth(cw.reference, 0, 1)
    angle = np.degrees(np.arctan2(t1.centre_hub_mm[:, 1], t1.centre_hub_mm[:, 0]))
    np.testing.assert_allclose(angle, -20.0, atol=0.1)
