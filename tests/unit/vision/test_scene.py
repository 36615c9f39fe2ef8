"""The scene prior measured from a rig's frames, against the synthetic rig's truth.

Frames of the ``small`` preset's reference session (1024 x 1024, markers about 10 px across
at 5 m) are rendered once for the module. The prior must hold every true marker: each
one's rectified depth inside the depth window and its projected diameter inside the size
window; a 16-bit file of the same data must give the same windows with its own white
level; a stated distance must be used as stated, and a wrong one must refuse frames with a
message that names it and says where the pairs are.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.measure import FrameError, StereoRig, measure_pair
from flapscope.vision.scene import SceneError, ScenePrior, probe_scene, white_level

AZIMUTHS = (0, 4, 9, 13)


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return SyntheticRig.from_preset("small", seed=2)


@pytest.fixture(scope="module")
def frames(rig: SyntheticRig) -> list[tuple[np.ndarray, np.ndarray]]:
    ref = rig.reference
    return [(f.left, f.right) for f in (rig.render_frame(ref, 0, a, glints=1) for a in AZIMUTHS)]


def _true_depths_and_sizes(rig: SyntheticRig) -> tuple[np.ndarray, np.ndarray]:
    """Rectified depths (mm) and projected diameters (px, left camera) of every marker of the
    reference and of the 8 deg state (the most flap) at every azimuth."""
    rect = StereoRig.from_calibration(rig.calibration).rectification
    f = rig.calibration.left.K[0][0]
    depths, sizes = [], []
    for state in (rig.reference, rig.states[-1]):
        for a in range(rig.rotor.azimuths_per_rev):
            t = rig.frame_truth(state, 0, a)
            z_rect = (t.centre_rig_mm @ rect.R1.T)[:, 2]
            depths.append(z_rect)
            sizes.append(f * t.diameter_mm / t.centre_rig_mm[:, 2])
    return np.concatenate(depths), np.concatenate(sizes)


def test_the_prior_holds_every_true_marker(rig: SyntheticRig, frames: list) -> None:
    prior = probe_scene(frames, rig.campaign, rig.calibration, where="4 reference frames")
    depth, size = _true_depths_and_sizes(rig)
    assert prior.near_mm < depth.min() and depth.max() < prior.far_mm, (
        prior.describe(),
        depth.min(),
        depth.max(),
    )
    # The window is a margin, not a guess: within a factor 1.5 of the true depths either way.
    assert prior.near_mm > depth.min() / 1.5 and prior.far_mm < 1.5 * depth.max()
    assert prior.marker_px[0] < size.min() and size.max() < prior.marker_px[1], (prior.marker_px, size.min())
    assert prior.white_level == 255.0
    assert prior.source == "measured on 4 reference frames"
    assert prior.stats["frames_with_pairs"] == len(AZIMUTHS)
    # Every frame's markers were matched (17 a frame, a few lost to glints or dim markers at most).
    assert prior.stats["pairs"] >= 15 * len(AZIMUTHS)
    assert ScenePrior.from_dict(prior.to_dict()) == prior


def test_a_sixteen_bit_file_gives_the_same_windows(rig: SyntheticRig, frames: list) -> None:
    """12 bits of data in a 16-bit file (x 16, 0..4080): white level 4095, the same windows."""
    wide = [(a.astype(np.uint16) * 16, b.astype(np.uint16) * 16) for a, b in frames]
    assert white_level([wide[0][0]]) == 4095.0
    p8 = probe_scene(frames, rig.campaign, rig.calibration)
    p16 = probe_scene(wide, rig.campaign, rig.calibration)
    assert p16.white_level == 4095.0
    assert p16.near_mm == pytest.approx(p8.near_mm, rel=0.01)
    assert p16.far_mm == pytest.approx(p8.far_mm, rel=0.01)
    assert p16.marker_px == pytest.approx(p8.marker_px, rel=0.02)
    assert p16.detect_options().min_contrast_dn == pytest.approx(
        4095.0 / 255.0 * p8.detect_options().min_contrast_dn, rel=1e-9
    )
    sr = StereoRig.from_calibration(rig.calibration)
    m8 = measure_pair(*frames[0], sr, options=p8.measure_options(sr, pitch_mm=90.0))
    m16 = measure_pair(*wide[0], sr, options=p16.measure_options(sr, pitch_mm=90.0))
    # The same markers, the same centres within a fraction of their noise (0.01 px against
    # ~0.02 px): the candidate threshold (25/255 of 4095 against 16 x 25) moves a blob's box
    # by a pixel now and then, and with it the window its centre is measured in.
    assert len(m16) == len(m8)
    assert np.abs(m16.uv_left - m8.uv_left).max() < 0.01


def test_a_stated_distance_is_used_as_stated(rig: SyntheticRig, frames: list) -> None:
    campaign = replace(rig.campaign, rig_distance_mm=5000.0)
    prior = probe_scene(frames, campaign, rig.calibration)
    assert prior.source == "campaign.json rig.distance_mm = 5000"
    assert prior.near_mm < 5000.0 < prior.far_mm
    # The measured depths are kept beside it, for the doctor.
    assert 4800.0 < prior.stats["depth_mm"][1] < 5200.0


def test_a_wrong_stated_distance_refuses_frames_and_says_why(rig: SyntheticRig, frames: list) -> None:
    """Stated 15 m for a rig at 5 m: the frame's pairs lie outside the window, and the error
    names the prior, its value, where the pairs really are, and what to do."""
    campaign = replace(rig.campaign, rig_distance_mm=15000.0)
    prior = probe_scene(frames, campaign, rig.calibration)
    sr = StereoRig.from_calibration(rig.calibration)
    with pytest.raises(FrameError) as exc:
        measure_pair(*frames[1], sr, options=prior.measure_options(sr, pitch_mm=90.0))
    message = str(exc.value)
    assert exc.value.reason == "outside_depth_prior", message
    assert "campaign.json rig.distance_mm = 15000" in message
    lo, hi = (float(v) for v in message.split(" at depths ")[1].split(" mm")[0].split("-"))
    assert 4700.0 < lo <= hi < 5300.0, message
    assert "state its distance" in message


def test_frames_without_markers_are_refused_with_what_was_tried(rig: SyntheticRig) -> None:
    h, w = rig.rig.height, rig.rig.width
    blank = np.full((h, w), 40, dtype=np.uint8)
    with pytest.raises(SceneError) as exc:
        probe_scene([(blank, blank)], rig.campaign, rig.calibration, where="1 frame of session 'x'")
    assert "no stereo marker pair in 1 frame of session 'x'" in str(exc.value)
    assert "from 5 to" in str(exc.value)
