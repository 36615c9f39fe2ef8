"""Marker ids of a layout with a second line of markers across the chord (markers[].chord_mm).

The synthetic rig with torsion (flapscope.synth.torsion) gives every marker's true rig-frame
centre; the ids must come back from the layout's 2D pattern whichever way the axis points,
with markers missing and points extra, and say so when the pattern cannot decide.
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.formats import MarkerSpec
from flapscope.synth import SyntheticRig
from flapscope.synth.torsion import torsion_rig
from flapscope.vision.ids import assign_ids


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return torsion_rig(SyntheticRig.from_preset("small", seed=0))


def axis_of(rig: SyntheticRig) -> tuple[np.ndarray, np.ndarray]:
    r, t = rig.hub_to_rig
    return t, r[:, 2]  # the hub origin and +Z, rig frame


def test_the_layout_has_six_stations_of_a_pair(rig: SyntheticRig) -> None:
    specs = rig.campaign.markers
    aft = [m for m in specs if m.chord_mm != 0.0]
    assert [m.radius_mm for m in aft] == [690.0, 960.0, 1230.0, 1500.0, 1770.0, 2040.0]
    assert [m.chord_mm for m in aft] == pytest.approx([-62.3] * 6)
    assert len(specs) == 23


@pytest.mark.parametrize("label", ["50rpm-col0", "750rpm-col8", "750rpm-col4-down-cyc1.0"])
def test_every_marker_is_named_with_or_without_the_chord_sign(rig: SyntheticRig, label: str) -> None:
    point, up = axis_of(rig)
    state = rig.state(label)
    for az in (0, 4, 9, 13):
        t = rig.frame_truth(state, 0, az)
        order = np.random.default_rng(az).permutation(len(t.marker_ids))  # any order
        pts = t.centre_rig_mm[order]
        for axis, sign in ((up, 1), (up, None), (-up, None)):
            res = assign_ids(pts, point, axis, rig.campaign.markers, blade=0, chord_sign=sign)
            assert res.proven_mask.all(), (label, az, res.unproven)
            assert res.ids.tolist() == t.marker_ids[order].tolist()
            assert res.missing == ()
        # The wrong sign, when stated, matches only the pitch axis line: the aft markers stay unproven.
        wrong = assign_ids(pts, point, up, rig.campaign.markers, blade=0, chord_sign=-1)
        assert not np.array_equal(wrong.ids, t.marker_ids[order])


def test_a_missing_partner_and_an_extra_point(rig: SyntheticRig) -> None:
    point, up = axis_of(rig)
    t = rig.frame_truth(rig.state("750rpm-col8"), 1, 7)
    keep = t.marker_ids != 21  # the aft marker of station 4 (1500 mm) not seen
    pts = np.vstack(
        [t.centre_rig_mm[keep], t.centre_rig_mm[0] + 45.0 * (t.centre_rig_mm[1] - t.centre_rig_mm[0]) / 90.0]
    )
    res = assign_ids(pts, point, up, rig.campaign.markers, blade=0, chord_sign=1)
    assert res.ids[:-1].tolist() == t.marker_ids[keep].tolist()
    assert not res.proven_mask[-1] and res.unproven == {"extra": 1}
    assert res.missing == (21,)


def test_a_layout_symmetric_across_the_chord_proves_nothing_without_the_sign() -> None:
    markers = [
        MarkerSpec(1, 0, 800.0, 44.0, chord_mm=30.0),
        MarkerSpec(2, 0, 800.0, 44.0, chord_mm=-30.0),
        MarkerSpec(3, 0, 1000.0, 44.0, chord_mm=30.0),
        MarkerSpec(4, 0, 1000.0, 44.0, chord_mm=-30.0),
    ]
    pts = np.array([[800.0, 30.0, 0.0], [800.0, -30.0, 0.0], [1000.0, 30.0, 0.0], [1000.0, -30.0, 0.0]])
    up = np.array([0.0, 0.0, 1.0])
    res = assign_ids(pts, np.zeros(3), up, markers)
    assert not res.proven_mask.any() and res.unproven == {"chord_ambiguous": 4}
    # With the sign (ccw, +Z up: +y is towards the leading edge) the pattern names them.
    res = assign_ids(pts, np.zeros(3), up, markers, chord_sign=1)
    assert res.ids.tolist() == [1, 2, 3, 4]
    res = assign_ids(pts, np.zeros(3), up, markers, chord_sign=-1)
    assert res.ids.tolist() == [2, 1, 4, 3]
