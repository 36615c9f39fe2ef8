"""The synthetic rig with chordwise marker pairs and a twisting blade (flapscope.synth.torsion)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.synth.config import TorsionConfig
from flapscope.synth.flap import section_pitch_deg
from flapscope.synth.torsion import aft_chord_mm, commanded_deg, torsion_rig, with_torsion


@pytest.fixture(scope="module")
def plain() -> SyntheticRig:
    return SyntheticRig.from_preset("small", seed=0)


@pytest.fixture(scope="module")
def rig(plain: SyntheticRig) -> SyntheticRig:
    return torsion_rig(plain)


def test_an_aft_marker_keeps_as_clear_of_the_trailing_edge_as_the_line_of_the_leading_edge(
    plain: SyntheticRig,
) -> None:
    r = plain.rotor
    aft = aft_chord_mm(r)
    assert aft == pytest.approx(-(0.75 * 130.0 - 22.0 - 13.2))
    # Rim to trailing edge 13.2 mm, rim to rim 18.3 mm across the chord.
    assert 0.75 * r.chord_mm + aft - 22.0 == pytest.approx(13.2)
    assert -aft - 44.0 == pytest.approx(18.3)
    assert with_torsion(r).chord_markers == tuple(
        (x, aft) for x in (690.0, 960.0, 1230.0, 1500.0, 1770.0, 2040.0)
    )
    with pytest.raises(ValueError, match="no room for a second 80 mm marker"):
        aft_chord_mm(type(r)(marker_diameter_mm=80.0))


def test_markers_sit_on_the_twisted_surface_at_their_chord(rig: SyntheticRig) -> None:
    """Each aft marker is its station's pitch-axis marker plus chord_mm along the section's chord,
    pitched by the blade's pitch, the built-in twist and the elastic twist at that arc length."""
    for label, az in (("50rpm-col0", 3), ("750rpm-col8", 11), ("750rpm-col4-down-cyc1.0", 0)):
        state = rig.state(label)
        t = rig.frame_truth(state, 1, az)
        shape = rig.frame_shape(state, 1, az)
        assert t.twist_tip_deg == shape.twist_tip_deg
        by_id = dict(zip(t.marker_ids.tolist(), t.centre_hub_mm, strict=True))
        for j, (radius, chord) in enumerate(rig.rotor.chord_markers):
            fore = int(np.flatnonzero((rig.marker_radii == radius) & (rig.marker_chord == 0.0))[0]) + 1
            aft = rig.rotor.marker_count + 1 + j
            d = by_id[fore] - by_id[aft]  # towards the leading edge, |d| = -chord
            assert np.linalg.norm(d) == pytest.approx(-chord, abs=1e-9)
            # The section's pitch: the angle of d against the horizontal normal to the blade line.
            psi = math.radians(shape.azimuth_deg)
            motion = np.array([-math.sin(psi), math.cos(psi), 0.0])  # ccw
            zeta = math.radians(shape.lag_deg)
            radial = np.array([math.cos(psi), math.sin(psi), 0.0])
            m = math.sin(zeta) * radial + math.cos(zeta) * motion
            pitch = math.degrees(math.asin(d[2] / np.linalg.norm(d)))
            s = radius - rig.rotor.hinge_offset_mm
            slope = float(rig.basis.slope(shape, np.array([s]))[0])
            want = float(section_pitch_deg(rig.rotor, shape, np.array([s]))[0])
            # d . Z = |d| sin(theta) cos(beta): the slope's cosine, as flapscope.rotor.torsion says.
            assert math.sin(math.radians(pitch)) == pytest.approx(
                math.sin(math.radians(want)) * math.sqrt(1 - slope**2), abs=1e-12
            )
            assert float(d @ m) / np.linalg.norm(d) == pytest.approx(math.cos(math.radians(want)), abs=1e-12)


def test_the_twist_model(rig: SyntheticRig) -> None:
    t = rig.rotor.torsion
    assert t is not None and t == TorsionConfig()
    tip = rig.rotor.blade_span_mm
    ref = rig.model_shape(rig.reference, 5)
    assert ref.twist_tip_deg == 0.0 and ref.pitch_deg == 0.0
    assert float(section_pitch_deg(rig.rotor, ref, np.array([tip]))[0]) == pytest.approx(t.builtin_tip_deg)
    state = rig.state("750rpm-col4-down-cyc1.0")
    for az in (0, 6):
        psi = math.radians(rig.rotor.azimuth_deg(az))
        c = 4.1  # the effective collective, with the backlash
        want = t.mean_tip_deg[0] + t.mean_tip_deg[1] * c
        want += sum(a * math.cos(k * psi - math.radians(p)) for k, (a, p) in enumerate(t.harmonics, start=1))
        want += t.cyclic_tip_deg_per_deg * 1.0 * math.cos(psi - math.radians(t.cyclic_phase_deg))
        shape = rig.model_shape(state, az)
        assert shape.twist_tip_deg == pytest.approx(want, abs=1e-12)
        assert shape.pitch_deg - commanded_deg(state, math.degrees(psi)) == pytest.approx(0.1, abs=1e-12)


def test_without_twist_the_pitch_axis_markers_render_as_in_the_one_line_rig(plain: SyntheticRig) -> None:
    flat = torsion_rig(plain, torsion=TorsionConfig(builtin_tip_deg=0.0, mean_tip_deg=(0.0, 0.0), harmonics=(),
                                                    cyclic_tip_deg_per_deg=0.0, scatter_tip_deg=0.0))  # fmt: skip
    state = plain.state("750rpm-col8")
    a = plain.render_frame(state, 0, 4, glints=1)
    b = flat.render_frame(state, 0, 4, glints=1)
    n = plain.rotor.marker_count
    np.testing.assert_array_equal(a.truth.centre_rig_mm, b.truth.centre_rig_mm[:n])
    np.testing.assert_array_equal(a.truth.centroid_left, b.truth.centroid_left[:n])
    np.testing.assert_array_equal(a.truth.flap_mm, b.truth.flap_mm[:n])
    # The images differ only around the aft markers.
    diff = np.argwhere(a.left != b.left)
    uv = b.truth.centroid_left[n:]
    near = np.min(np.hypot(*(diff[:, None, ::-1] - uv[None]).transpose(2, 0, 1)), axis=1)
    assert near.max() < 12.0
