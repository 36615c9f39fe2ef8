"""Flap physics against the paper's magnitudes (Ou et al. 2021, Table 3 and Figs 11-16)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flapscope.synth import State, SyntheticRig

TIP = 17  # the outermost marker, 2040 mm: the paper's "N-th marker"


@pytest.fixture(scope="module")
def rig() -> SyntheticRig:
    return SyntheticRig.from_preset("paper", seed=0)


def tip(rig: SyntheticRig, label: str, azimuth_index: int = 0) -> float:
    return float(rig.true_flap_mm(rig.state(label), azimuth_index, [TIP])[0])


def test_paper_states_are_table_1(rig: SyntheticRig) -> None:
    labels = [s.label for s in rig.states]
    assert len(labels) == 15
    assert labels[0] == "50rpm-col0" and rig.states[0].role == "reference"
    assert "750rpm-col4-up" in labels and "750rpm-col4-down" in labels
    assert [s.cyclic_deg for s in rig.states if s.cyclic_deg] == [0.5, 1.0, 1.5]
    assert all(s.collective_approach == "down" for s in rig.states if s.cyclic_deg)


def test_tip_flap_magnitudes(rig: SyntheticRig) -> None:
    # The paper: 25.955 mm at 0 deg and 136.620 mm at 8.5 deg, at 0 deg azimuth. The model
    # is tuned to within 1.5 mm and 3 mm of them (its coning is a smooth quadratic).
    assert tip(rig, "750rpm-col0") == pytest.approx(26.0, abs=1.5)
    assert tip(rig, "750rpm-col8.5") == pytest.approx(137.0, abs=3.0)
    # Flap rises with collective.
    sweep = [tip(rig, f"750rpm-col{c:g}") for c in (0, 1, 2, 3, 5, 6, 7, 8, 8.5)]
    assert all(b > a for a, b in itertools.pairwise(sweep))


def test_six_degree_revolution_range(rig: SyntheticRig) -> None:
    # The paper (Fig. 12): 93.196 mm at 0 deg, 79.197 mm at 160 deg: about 14 mm over a
    # revolution; we hold the peak-to-peak over the 18 azimuths to 14 +- 2 mm.
    f = np.array([tip(rig, "750rpm-col6", a) for a in range(18)])
    assert f.max() - f.min() == pytest.approx(14.0, abs=2.0)
    assert f[0] == pytest.approx(93.2, abs=2.0)


def test_down_approach_flaps_more_than_up(rig: SyntheticRig) -> None:
    # Backlash: "4 deg (down)" is really more collective than "4 deg (up)" (paper 3.4).
    diff = tip(rig, "750rpm-col4-down") - tip(rig, "750rpm-col4-up")
    assert 1.0 < diff < 5.0


def test_reference_is_flat_and_axisymmetric(rig: SyntheticRig) -> None:
    ref = rig.reference
    # Flap is measured against the reference, so the reference's own flap is zero ...
    for a in range(18):
        np.testing.assert_allclose(rig.true_flap_mm(ref, a), 0.0, atol=1e-12)
    # ... and its hub height is a small rigid coning: under 2 mm at the tip, the same at
    # every azimuth (so its markers' circles define the shaft axis exactly), zero at the hinge.
    z = np.array([rig.frame_truth(ref, 0, a).centre_hub_mm[:, 2] for a in (0, 5, 11)])
    assert np.abs(z).max() < 2.0
    shape0 = rig.model_shape(ref, 0)
    assert rig.basis.deflection(shape0, np.array([0.0]))[0] == 0.0


def test_cyclic_delta_is_a_lagged_one_per_rev(rig: SyntheticRig) -> None:
    # At 0.7 R the flap added by cyclic is d0 sin(psi + d2) + d3 exactly (paper Fig. 16),
    # with amplitude gain * cyclic * arm and its peak lagging the pitch peak (psi = 0).
    r07 = 0.7 * rig.rotor.tip_radius_mm
    j = int(np.argmin(np.abs(rig.marker_radii - r07)))
    base = rig.state("750rpm-col4-down")
    psi = np.radians([rig.rotor.azimuth_deg(a) for a in range(18)])
    for cyc in (0.5, 1.0, 1.5):
        st = rig.state(f"750rpm-col4-down-cyc{cyc:.1f}")
        d = np.array(
            [rig.true_flap_mm(st, a, [j + 1])[0] - rig.true_flap_mm(base, a, [j + 1])[0] for a in range(18)]
        )
        a_mat = np.column_stack([np.sin(psi), np.cos(psi), np.ones_like(psi)])
        coef, *_ = np.linalg.lstsq(a_mat, d, rcond=None)
        assert np.abs(a_mat @ coef - d).max() < 1e-9
        s = rig.marker_arc[j]
        expected = rig.flap.cyclic_gain * math.radians(cyc) * s
        assert math.hypot(coef[0], coef[1]) == pytest.approx(expected, rel=1e-9)
        peak = math.degrees(math.atan2(coef[0], coef[1]))  # d = A cos(psi - peak)
        assert peak == pytest.approx(rig.flap.cyclic_lag_deg, abs=1e-6)
        assert abs(coef[2]) < 1e-9


def test_higher_harmonics_decay(rig: SyntheticRig) -> None:
    # Harmonics 2/rev..5/rev of the tip flap at 4 deg fall off (paper Fig. 13).
    f = np.array([tip(rig, "750rpm-col4-up", a) for a in range(18)])
    amp = np.abs(np.fft.rfft(f)) / 9.0
    assert amp[1] > amp[2] > amp[3] > amp[4] > amp[5] > 0.05


def test_revolution_scatter_statistics(rig: SyntheticRig) -> None:
    # Each revolution's shape is perturbed: over 400 revolutions the tip's scatter about
    # the model is zero-mean with sigma near scatter_tip_mm (0.8 mm at 6 deg; sampling
    # error of sigma over 400 draws is 3.5 %, we allow 15 %).
    st = rig.state("750rpm-col6")
    s = rig.marker_arc[TIP - 1 : TIP]
    model = rig.basis.deflection(rig.model_shape(st, 3), s)[0]
    vals = np.array([rig.basis.deflection(rig.frame_shape(st, k, 3), s)[0] - model for k in range(400)])
    sigma = rig.flap.scatter_tip_mm + rig.flap.scatter_low_collective_mm * math.exp(-6.0)
    # coning 0.8, 1/rev 0.4 (cos and sin), bending 0.4: total variance 0.96 sigma^2
    assert vals.std() == pytest.approx(math.sqrt(0.96) * sigma, rel=0.15)
    assert abs(vals.mean()) < 4 * sigma / math.sqrt(400)


def test_state_labels() -> None:
    assert State.make(750, 4, approach="down", cyclic_deg=1.0).label == "750rpm-col4-down-cyc1.0"
    assert State.make(50, 0, role="reference").role == "reference"
