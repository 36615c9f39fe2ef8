"""The hub frame against the synthetic rig's truth (see conftest.py for the rig and its noise).

Targets from issue 4: the shaft axis within 0.02 deg and the origin within 0.5 mm, with
the rig's noise (0.3 mm lateral, 1.0 mm along the line of sight). With 10 revolutions
of the reference session the expected errors are about 0.002 deg and 0.12 mm (1 sigma;
the origin's error is dominated by the extrapolation of Z to the hinge radius), so the
targets leave a margin of about four sigma.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import pytest
from support.rotor_rig import Rig

from flapscope.rotor.errors import FitError
from flapscope.rotor.hub import HubFrame, build_hub_frame, frame_from_axis
from flapscope.rotor.paper import paper_rotation, paper_to_hub
from flapscope.rotor.points import PointTable


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    # atan2 of |a x b| and a.b stays accurate for tiny angles, where arccos loses digits.
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def _build(rig: Rig, pts: PointTable, **kw: object) -> HubFrame:
    opts: dict[str, object] = {
        "tip_radius_mm": rig.tip_radius_mm,
        "hinge_offset_mm": rig.hinge_offset_mm,
        "azimuths_per_rev": rig.azimuths_per_rev,
        "azimuth0_deg": rig.azimuth0_deg,
        "rotation": rig.rotation,
    }
    opts.update(kw)
    return build_hub_frame(pts, **opts)  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_joint_fit_meets_the_issue_targets_with_ten_revolutions(rig: Rig, seed: int) -> None:
    pts, _ = rig.session(revolutions=10, seed=seed)
    hf = _build(rig, pts)
    axis_err = _angle_deg(hf.axis_rig, rig.axis_rig)
    origin_err = float(np.linalg.norm(hf.origin_rig_mm - rig.origin_rig_mm))
    x_err = _angle_deg(hf.R_hub_from_rig[0], rig.R_hub_from_rig[0])
    assert axis_err < 0.02, f"axis error {axis_err:.4f} deg"
    assert origin_err < 0.5, f"origin error {origin_err:.3f} mm"
    # X from the blade at azimuth 0: lateral noise 0.3 mm over 10 revolutions at r up to 2 m.
    assert x_err < 0.02, f"X error {x_err:.4f} deg"
    assert hf.method == "joint" and not hf.rejected and hf.warnings == ()
    assert hf.rotation_observed == "ccw"
    # Per-marker residuals: the 3D distance of 0.3/0.3/1.0 mm noise from a circle is about 1.1 mm RMS.
    assert set(hf.residuals) == set(range(1, 18))
    assert all(0.8 < v < 1.4 for v in hf.residuals.values())


def test_noise_free_reference_gives_the_exact_frame(rig: Rig) -> None:
    pts, hub_true = rig.session(revolutions=1, seed=0, sigma_lateral_mm=0.0, sigma_depth_mm=0.0)
    hf = _build(rig, pts)
    assert np.allclose(hf.R_hub_from_rig, rig.R_hub_from_rig, rtol=0, atol=1e-9)
    assert np.allclose(hf.origin_rig_mm, rig.origin_rig_mm, rtol=0, atol=1e-6)
    assert np.allclose(hf.to_hub(pts.xyz_mm), hub_true, rtol=0, atol=1e-6)
    assert max(hf.residuals.values()) < 1e-6


def test_joint_fit_beats_the_papers_kmeans_combination(rig: Rig) -> None:
    # One revolution each over 12 seeds: the K-means mean of the largest cluster of the
    # markers' own axes against one axis through all of them. Measured over 40 seeds:
    # RMS 0.0047 deg (joint), 0.0097 deg (K-means), 0.0057 deg (plain mean of all axes);
    # over these 12: 0.0043 and 0.0081.
    joint, km = [], []
    for seed in range(12):
        pts, _ = rig.session(revolutions=1, seed=100 + seed)
        hj = _build(rig, pts)
        hk = _build(rig, pts, method="kmeans")
        joint.append(_angle_deg(hj.axis_rig, rig.axis_rig))
        km.append(_angle_deg(hk.axis_rig, rig.axis_rig))
        # The joint frame reports the paper's K-means axis beside its own, and their angle.
        assert hj.axis_kmeans_rig is not None
        assert _angle_deg(hj.axis_kmeans_rig, hk.axis_rig) < 1e-9
        assert hj.axis_kmeans_angle_deg == pytest.approx(_angle_deg(hk.axis_rig, hj.axis_rig), abs=1e-9)
    rms_joint, rms_km = float(np.sqrt(np.mean(np.square(joint)))), float(np.sqrt(np.mean(np.square(km))))
    assert rms_joint < 0.02 and rms_joint < 0.7 * rms_km, (rms_joint, rms_km)


@pytest.mark.parametrize(("rotation", "azimuth0_deg"), [("cw", 0.0), ("cw", 10.0), ("ccw", -30.0)])
def test_rotation_sense_and_azimuth0_are_honoured(
    rig_factory: Callable[..., Rig], rotation: str, azimuth0_deg: float
) -> None:
    rig = rig_factory(rotation=rotation, azimuth0_deg=azimuth0_deg)
    pts, hub_true = rig.session(revolutions=3, seed=5)
    hf = _build(rig, pts)
    # X must be the blade's direction at psi = 0 (not at index 0), Z up, the frame proper.
    assert _angle_deg(hf.R_hub_from_rig[0], rig.R_hub_from_rig[0]) < 0.02
    assert _angle_deg(hf.axis_rig, rig.axis_rig) < 0.02
    assert np.linalg.det(hf.R_hub_from_rig) == pytest.approx(1.0, abs=1e-12)
    assert hf.rotation_observed == rotation and hf.warnings == ()
    # Each azimuth's blade sits at its nominal angle (no lead-lag in this data).
    assert max(abs(v) for v in hf.azimuth_residual_deg.values()) < 0.05
    # Hub-frame points: the blade at index i has polar angle sign * psi_i.
    hub = hf.to_hub(pts.xyz_mm)
    assert np.allclose(hub, hub_true, atol=5.0)


def test_the_sense_of_rotation_decides_which_way_is_up(rig: Rig) -> None:
    """campaign.json's rotation is seen from +Z, so the blade's observed sense fixes Z's sign,
    wherever the cameras are: the true rotation gives the true axis; the opposite rotation
    gives the axis turned over (and every flap with it), never a silently wrong X."""
    pts, _ = rig.session(revolutions=2, seed=6)
    right = _build(rig, pts)
    assert right.up_from == "rotation" and right.rotation_observed == rig.rotation
    assert _angle_deg(right.axis_rig, rig.axis_rig) < 0.05
    wrong = _build(rig, pts, rotation="cw")
    assert wrong.rotation == wrong.rotation_observed == "cw"
    assert _angle_deg(wrong.axis_rig, -rig.axis_rig) < 0.05
    # Hub heights change sign: the reference's coning would read as droop.
    z_right = right.to_hub(pts.xyz_mm)[:, 2]
    z_wrong = wrong.to_hub(pts.xyz_mm)[:, 2]
    assert np.allclose(z_wrong, -z_right, atol=1e-6)


def test_rotation_mismatch_against_a_given_up_is_reported_not_silenced(rig: Rig) -> None:
    """With ``up_rig`` given, the sense is checked, not used: a mismatch is a warning (or an error)."""
    pts, _ = rig.session(revolutions=2, seed=6)
    hf = _build(rig, pts, rotation="cw", up_rig=rig.axis_rig)
    assert hf.rotation == "cw" and hf.rotation_observed == "ccw" and hf.up_from == "up_rig"
    assert any("turns ccw with increasing azimuth index" in w for w in hf.warnings)
    # The residuals show it too: the blade runs away from its nominal angle.
    assert max(abs(v) for v in hf.azimuth_residual_deg.values()) > 100.0
    with pytest.raises(FitError) as exc:
        _build(rig, pts, rotation="cw", strict_rotation=True, up_rig=rig.axis_rig)
    assert exc.value.reason == "rotation_mismatch"


def test_a_reference_that_cannot_show_the_sense_is_refused(rig: Rig) -> None:
    """Azimuth indices 0 and 9 of 18 are 180 deg apart: the turn could be either way."""
    pts, _ = rig.session(revolutions=2, seed=6)
    two = pts.select(np.isin(pts.azimuth_index, [0, 9]))
    with pytest.raises(FitError) as exc:
        _build(rig, two)
    assert exc.value.reason == "rotation_unknown" and "which side of the rotor is up" in str(exc.value)


def test_bad_marker_is_rejected_and_the_axis_survives(rig: Rig) -> None:
    pts, _ = rig.session(revolutions=3, seed=7)
    rng = np.random.default_rng(70)
    xyz = pts.xyz_mm.copy()
    bad = pts.marker_id == 9
    xyz[bad] += 8.0 * rng.standard_normal((int(bad.sum()), 3))  # a mislabelled / glinting marker
    hf = _build(rig, pts.with_xyz(xyz, pts.cov_mm2))
    assert set(hf.rejected) == {9} and "RMS" in hf.rejected[9]
    assert any(w.startswith("marker 9 left out") for w in hf.warnings)
    assert _angle_deg(hf.axis_rig, rig.axis_rig) < 0.02
    assert float(np.linalg.norm(hf.origin_rig_mm - rig.origin_rig_mm)) < 0.5


def test_without_covariances_the_fit_estimates_the_noise(rig: Rig) -> None:
    pts, _ = rig.session(revolutions=10, seed=8, with_cov=False)
    hf = _build(rig, pts)
    assert _angle_deg(hf.axis_rig, rig.axis_rig) < 0.02
    assert float(np.linalg.norm(hf.origin_rig_mm - rig.origin_rig_mm)) < 0.5


def test_unusable_reference_raises_a_typed_failure(rig: Rig) -> None:
    pts, _ = rig.session(revolutions=1, seed=9)
    few = pts.select(pts.azimuth_index < 3)  # 3 positions a marker: no circle with a residual
    with pytest.raises(FitError) as exc:
        _build(rig, few)
    assert exc.value.reason == "too_few_points"
    arc = pts.select(pts.azimuth_index < 4)  # 60 deg of arc only
    with pytest.raises(FitError, match="short_arc"):
        _build(rig, arc)


def test_dict_round_trip_and_inverse_transforms(rig: Rig) -> None:
    pts, _ = rig.session(revolutions=1, seed=10)
    hf = _build(rig, pts)
    back = HubFrame.from_dict(json.loads(json.dumps(hf.to_dict(), allow_nan=False)))
    assert np.array_equal(back.R_hub_from_rig, hf.R_hub_from_rig)
    assert np.array_equal(back.origin_rig_mm, hf.origin_rig_mm)
    assert back.residuals == hf.residuals and back.azimuth_residual_deg == hf.azimuth_residual_deg
    assert np.allclose(hf.to_rig(hf.to_hub(pts.xyz_mm)), pts.xyz_mm, rtol=0, atol=1e-9)
    hub_pts = hf.points_to_hub(pts)
    r = hf.R_hub_from_rig
    assert hub_pts.cov_mm2 is not None and pts.cov_mm2 is not None
    assert np.allclose(hub_pts.cov_mm2[5], r @ pts.cov_mm2[5] @ r.T, atol=1e-12)
    with pytest.raises(ValueError, match="not a proper rotation"):
        HubFrame.from_dict({**hf.to_dict(), "R_hub_from_rig": (-np.eye(3)).tolist()})


def test_papers_rotation_is_not_a_general_axis_to_z_rotation(rig: Rig) -> None:
    axis = rig.axis_rig  # tilted 1.5 deg from the rig's +z
    ours = frame_from_axis(axis, [1.0, 0.0, 0.0])
    assert np.allclose(ours @ axis, [0.0, 0.0, 1.0], atol=1e-15)
    assert np.linalg.det(ours) == pytest.approx(1.0, abs=1e-14)
    for a in (axis, np.array([0.0, 0.0, 1.0]), np.array([0.1, 0.2, 0.97])):
        mapped = paper_rotation(a) @ (a / np.linalg.norm(a))
        # Equations 4-8 send the axis about 90 deg away from Z (near -Y), even for the Z axis itself.
        assert _angle_deg(mapped, np.array([0.0, 0.0, 1.0])) > 80.0
    # On the flat reference blade that shows as hundreds of mm of false "height" variation.
    pts, _ = rig.session(revolutions=1, seed=0, sigma_lateral_mm=0.0, sigma_depth_mm=0.0)
    z_paper = paper_to_hub(pts.xyz_mm, axis, rig.origin_rig_mm)[:, 2]
    z_ours = (pts.xyz_mm - rig.origin_rig_mm) @ rig.R_hub_from_rig[2]
    assert np.ptp(z_ours) < 10.0 and np.ptp(z_paper) > 1000.0
