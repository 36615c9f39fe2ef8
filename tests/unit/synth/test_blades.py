"""Several marked blades of the synthetic rig: layouts, their own flap, and the rotor truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapscope.synth.blades import station_arc_mm
from flapscope.synth.config import BladesConfig
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.rotor_truth import RotorTruth, rotor_truth
from flapscope.synth.zoo import zoo_rig


@pytest.fixture(scope="module")
def rigs() -> tuple[SyntheticRig, SyntheticRig]:
    return SyntheticRig.from_preset("small"), SyntheticRig.from_preset("small", blades=BladesConfig(marked=4))


def test_layout_ids_blades_and_the_guide(rigs: tuple[SyntheticRig, SyntheticRig]) -> None:
    one, four = rigs
    assert [m.id for m in one.campaign.markers] == list(range(1, 18))
    markers = four.campaign.markers
    assert len(markers) == 4 * 17 + 1
    for b in range(4):
        mine = [m for m in markers if m.blade == b and not m.guide]
        assert [m.id for m in mine] == list(range(17 * b + 1, 17 * b + 18))
        assert [m.radius_mm for m in mine] == [600.0 + 90.0 * j for j in range(17)]
    (guide,) = [m for m in markers if m.guide]
    assert (guide.id, guide.blade, guide.radius_mm) == (69, 0, 510.0)
    # The campaign reads back with its guide (docs/formats.md).
    assert guide.to_dict()["guide"] is True and "guide" not in markers[0].to_dict()


def test_blade_zero_is_the_one_blade_rig_and_the_others_sit_at_their_azimuths(
    rigs: tuple[SyntheticRig, SyntheticRig],
) -> None:
    one, four = rigs
    state = one.states[4]  # 8 deg collective
    t1 = one.frame_truth(state, 1, 5)
    t4 = four.frame_truth(state, 1, 5)
    first = np.isin(t4.marker_ids, t1.marker_ids)
    np.testing.assert_array_equal(t4.centre_hub_mm[first], t1.centre_hub_mm)
    assert t4.blade is not None and t4.blade_angles_deg is not None
    psi = one.rotor.azimuth_deg(5)
    for b in range(4):
        rows = (t4.blade == b) & (t4.marker_ids != 69)
        xy = t4.centre_hub_mm[rows, :2]
        # ccw: the polar angle is the blade's azimuth minus its lag (behind), to 1e-6 deg.
        ang = math.degrees(math.atan2(xy[-1, 1] - xy[0, 1], xy[-1, 0] - xy[0, 0]))
        lag = t4.blade_angles_deg[rows][0, 1]
        assert ang == pytest.approx(((psi + 90 * b - lag + 180) % 360) - 180, abs=0.02)
        assert t4.blade_angles_deg[rows][0, 0] == pytest.approx(psi + 90 * b, abs=0.1)  # jitter 0.02 deg


def test_pitch_offsets_split_the_track_by_a_few_millimetres(rigs: tuple[SyntheticRig, SyntheticRig]) -> None:
    _, four = rigs
    rendered = {s.label: {(r, a) for r in range(2) for a in range(18)} for s in four.states}
    rows, doc = rotor_truth(four, rendered)
    for label in ("750rpm-col0", "750rpm-col8"):
        mine = [r for r in rows if r["session"] == label]
        split = np.array([r["track_model_mm"] for r in mine])
        assert 2.0 < np.ptp(split) < 10.0  # a few millimetres (docs/synth-truth.md)
        # The split is against the blades' mean at each azimuth: it sums to zero there.
        for j in range(18):
            assert sum(r["track_model_mm"] for r in mine if r["azimuth_index"] == j) == pytest.approx(
                0, abs=1e-9
            )
        # Blade 1 (+0.25 deg of pitch) flies highest, blade 2 (-0.18) lowest.
        mean = {b: np.mean([r["track_model_mm"] for r in mine if r["blade"] == b]) for b in range(4)}
        assert max(mean, key=mean.__getitem__) == 1 and min(mean, key=mean.__getitem__) == 2
    col8 = next(s for s in doc["sessions"] if s["session"] == "750rpm-col8")
    cones = [b["model"]["cone_deg"] for b in col8["blades"]]
    # The tip-path plane's cone is the blades' mean cone (every azimuth of each).
    assert col8["tip_path_plane"]["model"]["cone_deg"] == pytest.approx(np.mean(cones), abs=1e-9)
    # Expected (the frames' mean) is the model within the revolutions' scatter: 2 revolutions.
    for b in col8["blades"]:
        assert abs(b["expected"]["cone_deg"] - b["model"]["cone_deg"]) < 0.05


def test_the_station_flap_is_the_markers_flap_read_at_that_radius(
    rigs: tuple[SyntheticRig, SyntheticRig],
) -> None:
    # The station's h from the shape against the markers' true flap (truth markers/*.csv) at
    # their true radii, interpolated at r_s: the markers around r_s, a cubic, within 0.002 mm.
    _, four = rigs
    state = four.states[4]
    r_s = 1995.0
    truth = RotorTruth(four, {}, station_r_mm=r_s)
    for blade in (0, 2):
        ft = four.frame_truth(state, 0, 7)
        ref_model = four.blade_model_shape(four.reference, blade, four.blade_azimuth_deg(7, blade))
        shape = four.blade_frame_shape(state, 0, 7, blade)
        h = truth._h(shape, ref_model)
        assert ft.blade is not None
        rows = (ft.blade == blade) & (ft.radius_mm >= 1770)
        r = np.hypot(ft.centre_hub_mm[rows, 0], ft.centre_hub_mm[rows, 1])
        coef = np.polyfit(r - r_s, ft.flap_mm[rows], 3)
        assert h == pytest.approx(coef[-1], abs=0.002)
        s = station_arc_mm(four.rotor, four.basis, shape, r_s)
        assert s > r_s - four.rotor.hinge_offset_mm  # the flapped blade has moved in: a longer arc


def test_zoo_rigs_mark_several_blades() -> None:
    rig = zoo_rig("far-cross", "small", marked_blades=0)
    assert rig.blades.marked == 4 and len(rig.campaign.markers) == 4 * 12 + 1
    with pytest.raises(ValueError, match=r"marked blades must be 1\.\.4"):
        zoo_rig("far-cross", "small", marked_blades=5)
