"""Chordwise markers on several marked blades: the torsion layout on every marked blade of the
synthetic rig (flapscope.synth.blades, flapscope.synth.torsion), each pair on its own blade's
twisted surface."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapscope.formats import parse_campaign
from flapscope.rotor.torsion_layout import torsion_stations
from flapscope.synth.config import BladesConfig
from flapscope.synth.flap import BladeShape, section_pitch_deg
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.torsion import torsion_rig, torsion_truth

LINE = 17  # the small preset's markers on the pitch axis
AFT = 6  # an aft partner for every third of them


@pytest.fixture(scope="module")
def rigs() -> tuple[SyntheticRig, SyntheticRig]:
    one = torsion_rig(SyntheticRig.from_preset("small"))
    four = torsion_rig(SyntheticRig.from_preset("small", blades=BladesConfig(marked=4)))
    return one, four


def test_every_marked_blade_carries_the_chordwise_layout_and_blade_0_its_guide(
    rigs: tuple[SyntheticRig, SyntheticRig],
) -> None:
    one, four = rigs
    k = LINE + AFT
    assert four.blades == BladesConfig(marked=4)  # torsion_rig keeps the marked blades
    assert [m.id for m in one.campaign.markers] == list(range(1, k + 1))
    markers = four.campaign.markers
    assert len(markers) == 4 * k + 1
    aft = four.rotor.chord_markers
    for b in range(4):
        mine = [m for m in markers if m.blade == b and not m.guide]
        assert [m.id for m in mine] == list(range(k * b + 1, k * (b + 1) + 1))
        assert [(m.radius_mm, m.chord_mm) for m in mine] == [
            (600.0 + 90.0 * j, 0.0) for j in range(LINE)
        ] + list(aft)
        assert len(torsion_stations(markers, blade=b)) == AFT
    (guide,) = [m for m in markers if m.guide]
    assert (guide.id, guide.blade, guide.radius_mm, guide.chord_mm) == (4 * k + 1, 0, 510.0, 0.0)
    # campaign.json with both additions reads back as it was written (docs/formats.md).
    doc = four.campaign.to_dict()
    assert parse_campaign(doc, "campaign.json") == four.campaign
    assert {"chord_mm", "guide"} <= {key for m in doc["markers"] for key in m}


def test_blade_0_renders_as_on_the_one_blade_torsion_rig(rigs: tuple[SyntheticRig, SyntheticRig]) -> None:
    one, four = rigs
    state = one.state("750rpm-col8")
    t1 = one.frame_truth(state, 1, 7)
    t4 = four.frame_truth(state, 1, 7)
    first = np.isin(t4.marker_ids, t1.marker_ids)
    np.testing.assert_array_equal(t4.marker_ids[first], t1.marker_ids)
    np.testing.assert_array_equal(t4.centre_hub_mm[first], t1.centre_hub_mm)
    np.testing.assert_array_equal(t4.flap_mm[first], t1.flap_mm)
    assert t4.twist_tip_deg == t1.twist_tip_deg != 0.0


def test_each_blade_s_pairs_sit_on_its_own_twisted_surface(rigs: tuple[SyntheticRig, SyntheticRig]) -> None:
    """Blade b's aft marker is its fore partner plus chord_mm along its own section's chord, pitched
    by blade b's own pitch (its offset), built-in twist and elastic twist, to 1e-12."""
    _, four = rigs
    k = LINE + AFT
    state = four.state("750rpm-col4-down-cyc1.0")
    t = four.frame_truth(state, 1, 4)
    by_id = dict(zip(t.marker_ids.tolist(), t.centre_hub_mm, strict=True))
    twists = set()
    for b in range(4):
        shape = four.blade_frame_shape(state, 1, 4, b)
        twists.add(round(shape.twist_tip_deg, 9))
        for j, (radius, chord) in enumerate(four.rotor.chord_markers):
            fore = b * k + 1 + round((radius - 600.0) / 90.0)
            aft = b * k + LINE + 1 + j
            d = by_id[fore] - by_id[aft]
            assert np.linalg.norm(d) == pytest.approx(-chord, abs=1e-9)
            s = radius - four.rotor.hinge_offset_mm
            slope = float(four.basis.slope(shape, np.array([s]))[0])
            want = float(section_pitch_deg(four.rotor, shape, np.array([s]))[0])
            assert d[2] / np.linalg.norm(d) == pytest.approx(
                math.sin(math.radians(want)) * math.sqrt(1 - slope**2), abs=1e-12
            )
    assert len(twists) == 4  # each blade twists by its own scatter and azimuth


def test_the_true_flap_of_an_aft_marker_rises_with_its_section_s_pitch(
    rigs: tuple[SyntheticRig, SyntheticRig],
) -> None:
    """true_flap_mm of an aft marker of blade b: its fore partner's plus chord_mm times the change of
    the section's chordwise rise, sin(theta) cos(slope), from the reference to the state (model)."""
    _, four = rigs
    k = LINE + AFT
    state = four.state("750rpm-col8")
    az = 11
    for b in (1, 3):
        psi = four.blade_azimuth_deg(az, b)
        shape = four.blade_model_shape(state, b, psi)
        ref = four.blade_model_shape(four.reference, b, psi)
        for j, (radius, chord) in enumerate(four.rotor.chord_markers):
            fore = b * k + 1 + round((radius - 600.0) / 90.0)
            aft = b * k + LINE + 1 + j
            s = np.array([radius - four.rotor.hinge_offset_mm])

            flap = four.true_flap_mm(state, az, [fore, aft])
            assert flap[1] - flap[0] == pytest.approx(
                chord * (_rise(four, shape, s) - _rise(four, ref, s)), abs=1e-9
            )
            assert abs(flap[1] - flap[0]) > 0.5  # 8 deg of collective: the aft marker drops


def _rise(rig: SyntheticRig, shape: BladeShape, s: np.ndarray) -> float:
    """sin(theta) cos(slope) of ``shape``'s section at arc length ``s`` (1,): the chord's rise."""
    th = math.radians(float(section_pitch_deg(rig.rotor, shape, s)[0]))
    w1 = float(rig.basis.slope(shape, s)[0])
    return math.sin(th) * math.sqrt(1 - w1**2)


def test_the_twist_truth_is_blade_0_s(rigs: tuple[SyntheticRig, SyntheticRig]) -> None:
    one, four = rigs
    frames = [four.frame_truth(s, 0, a) for s in four.states for a in range(0, 18, 6)]
    rows = torsion_truth(four, frames)
    one_rows = torsion_truth(one, [one.frame_truth(s, 0, a) for s in one.states for a in range(0, 18, 6)])
    assert rows and {int(r["fore_marker_id"]) for r in rows} <= set(range(1, LINE + 1))
    assert rows == one_rows  # blade 0 is the one-blade rig's
