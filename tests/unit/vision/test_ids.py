"""Marker ids from radii about the shaft axis, and the first axis from blade lines (rig truth, no images)."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.rotor.errors import FitError
from flapscope.rotor.shaft import axis_from_blade_lines
from flapscope.synth import SyntheticRig
from flapscope.vision.ids import assign_ids, radii_from_axis


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return SyntheticRig.from_preset("paper", seed=0)


def _true_axis(rig: SyntheticRig) -> tuple[np.ndarray, np.ndarray]:
    r, t = rig.hub_to_rig
    return t, r[:, 2]


def test_radii_of_points_about_an_axis() -> None:
    r = radii_from_axis(
        np.array([[3.0, 4.0, 10.0], [0.0, 0.0, -2.0]]), np.zeros(3), np.array([0.0, 0.0, 2.0])
    )
    assert np.allclose(r, [5.0, 0.0])


def test_ids_of_a_full_blade_either_way_round(rig: SyntheticRig) -> None:
    tr = rig.frame_truth(rig.states[8], 0, 5)
    p, a = _true_axis(rig)
    for order in (slice(None), slice(None, None, -1)):
        res = assign_ids(tr.centre_rig_mm[order], p, a, rig.campaign.markers)
        assert np.array_equal(res.ids, tr.marker_ids[order])
        assert res.missing == () and res.unproven == {}
        assert abs(res.offset_mm) < 5.0, res.offset_mm  # coning shortens radii by < 1 mm


def test_common_offset_missing_and_extra_markers(rig: SyntheticRig) -> None:
    """Radii 12 mm long (a layout drawing off, or a poor axis), markers 3 and 10 unseen, one
    extra point half way between markers 6 and 7, and one point duplicated."""
    tr = rig.frame_truth(rig.states[8], 0, 5)
    p, a = _true_axis(rig)
    pts = tr.centre_rig_mm
    outward = (pts[-1] - pts[0]) / np.linalg.norm(pts[-1] - pts[0])
    shifted = pts + 12.0 * outward
    keep = [i for i in range(17) if tr.marker_ids[i] not in (3, 10)]
    extra = (shifted[5] + shifted[6]) / 2.0
    dup = shifted[12] + 0.5 * outward
    test = np.vstack([shifted[keep[:5]], extra, shifted[keep[5:10]], shifted[12], dup, shifted[keep[11:]]])
    res = assign_ids(test, p, a, rig.campaign.markers)
    assert res.offset_mm == pytest.approx(12.0, abs=1.0)
    assert res.missing == (3, 10, 13)
    assert res.unproven == {"extra": 1, "duplicate": 2}
    assert res.proven_mask.sum() == 14 and np.array_equal(res.proven_mask, res.ids > 0)
    proven = res.ids[res.ids > 0]
    assert np.all(np.diff(proven) > 0)
    assert set(proven) == set(tr.marker_ids) - {3, 10, 13}


def test_axis_from_blade_lines_of_the_reference_session(rig: SyntheticRig) -> None:
    """18 azimuths of the flat reference: the axis within 0.2 deg and 3 mm, ids all right."""
    frames = [rig.frame_truth(rig.reference, 0, az).centre_rig_mm for az in range(18)]
    point, direction = axis_from_blade_lines(frames)
    p, a = _true_axis(rig)
    angle = np.degrees(np.arccos(abs(direction @ a)))
    miss = radii_from_axis(point[None], p, a)[0]
    assert angle < 0.2 and miss < 3.0, f"axis off by {angle:.3f} deg, {miss:.2f} mm"
    for pts in frames[::5]:
        res = assign_ids(pts, point, direction, rig.campaign.markers)
        assert np.array_equal(res.ids, np.arange(1, 18))


def test_axis_from_few_azimuths_is_still_good_for_ids(rig: SyntheticRig) -> None:
    frames = [rig.frame_truth(rig.states[4], 0, az).centre_rig_mm for az in (1, 5, 9)]
    point, direction = axis_from_blade_lines(frames)
    res = assign_ids(frames[0], point, direction, rig.campaign.markers)
    assert np.array_equal(res.ids, np.arange(1, 18)), res


def test_axis_needs_lines_at_different_azimuths(rig: SyntheticRig) -> None:
    pts = rig.frame_truth(rig.reference, 0, 0).centre_rig_mm
    with pytest.raises(FitError, match="at least 2"):
        axis_from_blade_lines([pts])
    with pytest.raises(FitError, match="parallel"):
        axis_from_blade_lines([pts, pts + 1.0])
