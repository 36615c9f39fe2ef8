"""Several marked blades in one frame: blade lines grouped, matched line to line, never mixed."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.pipeline.frames import Measurer, measure_scene
from flapscope.pipeline.labelling import label_frames
from flapscope.synth.config import BladesConfig
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.zoo import zoo_rig
from flapscope.vision.blade_lines import BladeSplit, blade_groups
from flapscope.vision.markers import detect_markers_many
from flapscope.vision.measure import measure_detections


def _measurer(rig: SyntheticRig) -> Measurer:
    ref = rig.reference
    n = rig.rotor.azimuths_per_rev
    frames = [rig.render_frame(ref, 0, a) for a in range(0, n, n // 4)]
    scene = measure_scene(rig.campaign, rig.calibration, [(f.left, f.right) for f in frames], where="test")
    return Measurer(rig.campaign, rig.calibration, scene)


def _truth_blade(
    points_rig: np.ndarray, truth_rig: np.ndarray, blades: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    d = np.linalg.norm(points_rig[:, None, :] - truth_rig[None, :, :], axis=2)
    return blades[d.argmin(axis=1)], d.min(axis=1)


def test_the_split_follows_the_layout() -> None:
    rig = zoo_rig("paper", "small", marked_blades=4)
    split = BladeSplit.of_campaign(rig.campaign)
    assert split is not None and split.blades == 4 and split.diameter_mm == 44.0
    # Three of the largest spacing (90 mm), well under half the nearest markers of two blades
    # (the guide at 510 mm and blade 1's first marker at 600 mm, 90 deg apart: 787 mm).
    assert split.link_mm == pytest.approx(270.0)
    assert BladeSplit.of_campaign(zoo_rig("paper", "small").campaign) is None  # one marked blade


def test_groups_join_a_line_and_keep_lines_apart() -> None:
    # Two lines 90 px apart at 1 px/mm with markers 20 px apart, one with a gap of a marker.
    a = np.array([[0.0, 20.0 * k] for k in range(10) if k != 4])
    b = np.array([[90.0, 20.0 * k] for k in range(8)])
    groups = blade_groups(np.vstack([a, b]), np.full(len(a) + len(b), 1.0), link_mm=45.0)
    assert [g.size for g in groups] == [9, 8]
    assert set(groups[0].tolist()) == set(range(9))


@pytest.mark.parametrize("name", ["vertical", "paper"])
def test_neighbouring_blades_are_never_confused(name: str) -> None:
    # The vertical rig: 5 blades 72 deg apart, 21 markers each (the guide at 440 mm); the
    # paper rig: 4 blades, two of them always collinear through the hub in the images.
    rig = zoo_rig(name, "small", marked_blades=0)
    m = _measurer(rig)
    state = next(s for s in rig.states if s.label == "750rpm-col8")
    for az in (0, 3, 7):
        f = rig.render_frame(state, 0, az, glints=2)
        fp = m.measure(f.left, f.right, revolution=0, azimuth_index=az)
        meas = fp.measurement
        assert meas.group is not None and f.truth.blade is not None
        blade, dist = _truth_blade(meas.xyz_rig_mm, f.truth.centre_rig_mm, f.truth.blade)
        assert dist.max() < 3.0  # every point is a true marker's (its own pair)
        for g in np.unique(meas.group):
            assert np.unique(blade[meas.group == g]).size == 1, (az, g)  # one blade a line
        seen = {int(b) for b in blade}
        assert seen == set(range(rig.rotor.blade_count)), (az, seen)
        assert len(meas) >= 0.95 * len(f.truth.marker_ids)


def test_a_frame_with_a_blade_hidden_keeps_the_others() -> None:
    rig = zoo_rig("paper", "small", marked_blades=4)
    m = _measurer(rig)
    state = next(s for s in rig.states if s.label == "750rpm-col8")
    f = rig.render_frame(state, 0, 5)
    assert f.truth.blade is not None
    det_l, det_r = detect_markers_many([f.left, f.right], m.options.detect)
    # Blade 2 hidden from the right camera (its markers' detections removed).
    hidden = f.truth.centroid_right[f.truth.blade == 2]
    near = np.linalg.norm(det_r.centres[:, None, :] - hidden[None, :, :], axis=2).min(axis=1) < 3.0
    meas = measure_detections(det_l, det_r.take(~near), m.rig, options=m.options)
    blade, dist = _truth_blade(meas.xyz_rig_mm, f.truth.centre_rig_mm, f.truth.blade)
    assert dist.max() < 3.0 and 2 not in set(blade.tolist())
    for b in (0, 1, 3):
        assert int((blade == b).sum()) >= 0.95 * int((f.truth.blade == b).sum())
    assert meas.rejected.get("match:no_blade_partner", 0) >= int((f.truth.blade == 2).sum()) - 2


def test_two_of_four_blades_marked() -> None:
    # Blades 0 and 1 carry markers, 2 and 3 are bare: the split keeps the marked ones apart and
    # stage 2 names them from their places (the bare blades' places hold no line).
    rig = SyntheticRig.from_preset("small", blades=BladesConfig(marked=2))
    split = BladeSplit.of_campaign(rig.campaign)
    assert split is not None and split.blades == 2
    m = _measurer(rig)
    state = next(s for s in rig.states if s.label == "750rpm-col8")
    frames, truths = [], []
    for az in (0, 4, 9, 13):
        f = rig.render_frame(state, 0, az)
        frames.append(m.measure(f.left, f.right, revolution=0, azimuth_index=az))
        truths.append(f.truth)
    r, t = rig.hub_to_rig
    lab = label_frames(frames, rig.campaign, t, r[:, 2], bias=False, rig=None, x_axis=r[:, 0])
    assert lab.naming is not None and lab.naming.by == "guide" and set(lab.naming.frames_by_blade) == {0, 1}
    blade_of = {s.id: s.blade for s in rig.campaign.markers}
    for f, truth in zip(frames, truths, strict=True):
        sel = (lab.points.revolution == f.revolution) & (lab.points.azimuth_index == f.azimuth_index)
        xyz = lab.points.xyz_mm[sel]
        nearest = truth.marker_ids[
            np.linalg.norm(xyz[:, None, :] - truth.centre_rig_mm[None], axis=2).argmin(axis=1)
        ]
        np.testing.assert_array_equal(lab.points.marker_id[sel], nearest)
        assert {blade_of[int(i)] for i in nearest} == {0, 1}
