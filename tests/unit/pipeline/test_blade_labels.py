"""Which blade each blade line is: by the guide marker, by the trigger, or by convention."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flapscope.formats import Campaign
from flapscope.pipeline.frames import FramePoints, Measurer, measure_scene
from flapscope.pipeline.labelling import Labelled, label_frames
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.zoo import zoo_rig

AZIMUTHS = (0, 5, 11, 17)


@pytest.fixture(scope="module")
def measured() -> tuple[SyntheticRig, list[FramePoints], list[np.ndarray]]:
    """The `above` rig (3 blades, 24 azimuths: a blade spacing is 8 trigger steps), every blade
    marked, four frames of its 8 deg state measured, and each frame's true marker centres."""
    rig = zoo_rig("above", "small", marked_blades=0)
    ref = [rig.render_frame(rig.reference, 0, a) for a in (0, 6, 12, 18)]
    scene = measure_scene(rig.campaign, rig.calibration, [(f.left, f.right) for f in ref], where="test")
    m = Measurer(rig.campaign, rig.calibration, scene)
    state = next(s for s in rig.states if s.label == "750rpm-col8")
    frames, truths = [], []
    for az in AZIMUTHS:
        f = rig.render_frame(state, 0, az)
        frames.append(m.measure(f.left, f.right, revolution=0, azimuth_index=az))
        truths.append(f.truth)
    return rig, frames, truths


def _label(rig: SyntheticRig, frames: list[FramePoints], campaign: Campaign, *, hub: bool) -> Labelled:
    r, t = rig.hub_to_rig  # the true hub frame: X_rig = R X_hub + t
    return label_frames(frames, campaign, t, r[:, 2], bias=False, rig=None, x_axis=r[:, 0] if hub else None)


def _true_ids(labelled: Labelled, truths: list, frames: list[FramePoints]) -> np.ndarray:
    """The true id of each labelled point: the nearest true marker of its frame."""
    out = []
    by_rev_az = {(f.revolution, f.azimuth_index): t for f, t in zip(frames, truths, strict=True)}
    pts = labelled.points
    for k in range(len(pts)):
        t = by_rev_az[(int(pts.revolution[k]), int(pts.azimuth_index[k]))]
        out.append(int(t.marker_ids[np.argmin(np.linalg.norm(t.centre_rig_mm - pts.xyz_mm[k], axis=1))]))
    return np.array(out)


def _shifted(frames: list[FramePoints], steps: int, n_az: int) -> list[FramePoints]:
    return [FramePoints(f.revolution, (f.azimuth_index + steps) % n_az, f.measurement) for f in frames]


def test_the_guide_and_the_trigger_agree(measured: tuple[SyntheticRig, list[FramePoints], list]) -> None:
    rig, frames, truths = measured
    lab = _label(rig, frames, rig.campaign, hub=True)
    assert lab.naming is not None and lab.naming.by == "guide" and lab.naming.shift == 0
    assert lab.naming.guide_frames == len(frames) and lab.naming.warning is None
    assert set(lab.naming.frames_by_blade) == {0, 1, 2}
    np.testing.assert_array_equal(lab.points.marker_id, _true_ids(lab, truths, frames))


def test_the_guide_names_blade_0_when_the_trigger_is_a_blade_out(
    measured: tuple[SyntheticRig, list[FramePoints], list],
) -> None:
    # The trigger one blade spacing out (8 steps of 24): its azimuth indices put every blade
    # where the next one is; the guide marker still names each blade line.
    rig, frames, truths = measured
    off = _shifted(frames, 8, rig.rotor.azimuths_per_rev)
    lab = _label(rig, off, rig.campaign, hub=True)
    assert lab.naming is not None and lab.naming.by == "guide" and lab.naming.shift != 0
    assert lab.naming.warning is not None and "trigger" in lab.naming.warning
    np.testing.assert_array_equal(lab.points.marker_id, _true_ids(lab, truths, off))


def test_without_a_guide_the_trigger_names_the_blades(
    measured: tuple[SyntheticRig, list[FramePoints], list],
) -> None:
    rig, frames, truths = measured
    no_guide = replace(rig.campaign, markers=tuple(replace(m, guide=False) for m in rig.campaign.markers))
    lab = _label(rig, frames, no_guide, hub=True)
    assert lab.naming is not None and lab.naming.by == "trigger" and lab.naming.warning is None
    np.testing.assert_array_equal(lab.points.marker_id, _true_ids(lab, truths, frames))
    # Trusting a trigger a blade out names every blade as the next one: the markers' ids are
    # their layout's on the wrong blade (ids 15 apart: 14 markers a blade, and the guide).
    off = _shifted(frames, 8, rig.rotor.azimuths_per_rev)
    wrong = _label(rig, off, no_guide, hub=True)
    blade_of = {m.id: m.blade for m in no_guide.markers}
    true_blades = np.array([blade_of[int(i)] for i in _true_ids(wrong, truths, off)])
    got = np.array([blade_of[int(i)] for i in wrong.points.marker_id])
    assert np.all(got != true_blades)
    # Before the hub frame, without a guide: blade 0 by convention, and a warning that says so.
    first = _label(rig, frames, no_guide, hub=False)
    assert first.naming is not None and first.naming.by == "convention"
    assert first.naming.warning is not None and "guide" in first.naming.warning
