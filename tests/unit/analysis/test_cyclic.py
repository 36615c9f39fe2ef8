"""Cyclic-pitch deltas: pairing with the 0-cyclic base, deltas per marker and at 0.7 R, 1/rev sine fits."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.flap_data import HINGE_MM, TIP_MM, FlapFn, flap_session

from flapscope.analysis.cyclic import (
    SessionDescriptor,
    cyclic_delta_at,
    cyclic_delta_per_marker,
    fit_cyclic_sine,
    pair_cyclic_sessions,
)
from flapscope.analysis.paper_law import smoothing_gain
from flapscope.formats.models import Session
from flapscope.rotor.errors import FitError

D_AMP_TIP = 6.0  # mm of 1/rev delta at the tip (r - hinge = 1950 mm), per cyclic degree
D_PHASE = -70.0
D_OFFSET = 0.8


def base_flap(r: np.ndarray, psi: np.ndarray, rev: np.ndarray) -> np.ndarray:
    dr = (r - HINGE_MM) / 1950.0
    return 1950.0 * dr * np.tan(np.radians(3.0)) + 5.0 * dr**2 + 1.5 * dr * np.cos(np.radians(2 * psi))


def cyclic_flap(cyc: float) -> FlapFn:
    def f(r: np.ndarray, psi: np.ndarray, rev: np.ndarray) -> np.ndarray:
        dr = (r - HINGE_MM) / 1950.0
        delta = cyc * D_AMP_TIP * np.sin(np.radians(psi + D_PHASE)) + D_OFFSET
        return base_flap(r, psi, rev) + dr * delta

    return f


def _phase_err(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_pairing_follows_the_papers_table_1() -> None:
    states = [("ref", 50, 0, 0, None)] + [(f"c{c}", 750, c, 0, None) for c in (0, 1, 2, 3, 5, 6, 7, 8, 8.5)]
    states += [("c4up", 750, 4, 0, "up"), ("c4down", 750, 4, 0, "down")]
    states += [(f"c4down-cyc{c}", 750, 4, c, "down") for c in (0.5, 1.0, 1.5)]
    states += [("c4-cyc1-noapproach", 750, 4, 1.0, None), ("c6-cyc1-600rpm", 600, 6, 1.0, None)]
    sessions = [SessionDescriptor(lab, rpm, col, cyc, app) for lab, rpm, col, cyc, app in states]
    pairing = pair_cyclic_sessions(sessions)
    assert [(p.label, p.base_label, p.cyclic_deg) for p in pairing.pairs] == [
        ("c4down-cyc0.5", "c4down", 0.5),
        ("c4down-cyc1.0", "c4down", 1.0),
        ("c4down-cyc1.5", "c4down", 1.5),
    ]
    reasons = dict(pairing.unpaired)
    assert reasons["c4-cyc1-noapproach"] == "no 0-cyclic session at 750 r/min, collective 4 deg"
    assert "600 r/min" in reasons["c6-cyc1-600rpm"]
    # Without matching the approach, 4 deg has two bases: ambiguous, and said so.
    loose = dict(pair_cyclic_sessions(sessions, match_approach=False).unpaired)
    assert "2 0-cyclic sessions" in loose["c4down-cyc1.0"]
    json.dumps(pairing.to_dict(), allow_nan=False)
    s = Session("camp", "x", "measurement", 750.0, 4.0, 1.0, 18, collective_approach="down")
    assert SessionDescriptor.from_session(s) == SessionDescriptor("x", 750.0, 4.0, 1.0, "down")


def test_sine_fit_is_exact_on_exact_data() -> None:
    psi = np.arange(18) * 20.0 + 10.0
    d = 3.2 * np.sin(np.radians(psi - 130.0)) - 0.4
    fit = fit_cyclic_sine(psi, d)
    assert fit.amplitude_mm == pytest.approx(3.2, abs=1e-12)
    assert _phase_err(fit.phase_deg, -130.0) < 1e-10
    assert fit.offset_mm == pytest.approx(-0.4, abs=1e-12)
    assert fit.rms_mm < 1e-12 and fit.dof == 15
    assert np.allclose(fit.evaluate(psi), d, atol=1e-12)
    with pytest.raises(FitError, match="too_few_points"):
        fit_cyclic_sine(psi[:3], d[:3])
    with pytest.raises(FitError, match="bad_weights"):
        fit_cyclic_sine(psi, d, sigma_mm=np.zeros(18))


@pytest.mark.parametrize("cyc", [0.5, 1.0, 1.5])
def test_deltas_and_sine_fits_against_truth(cyc: float) -> None:
    # 30 revolutions a session, 1.0 mm noise a sample: a row's flap is known to about
    # 1.16 / sqrt(30) = 0.21 mm, a delta to 0.3 mm; a sine through 18 such deltas has
    # amplitude and offset errors of 0.3 sqrt(2/18) = 0.1 mm and 0.07 mm.
    base = flap_session(base_flap, revolutions=30, seed=51, sigma_mm=1.0).table
    cyc_t = flap_session(cyclic_flap(cyc), revolutions=30, seed=52 + int(10 * cyc), sigma_mm=1.0).table
    per = cyclic_delta_per_marker(cyc_t, base)
    assert sorted(per) == list(range(1, 18))
    tip = per[17]
    scale = (2040.0 - HINGE_MM) / 1950.0
    fit = fit_cyclic_sine(tip.azimuth_deg, tip.delta_mm, sigma_mm=tip.delta_se_mm)
    assert fit.amplitude_mm == pytest.approx(cyc * D_AMP_TIP * scale, abs=4 * fit.amplitude_se_mm)
    assert fit.offset_mm == pytest.approx(D_OFFSET * scale, abs=4 * fit.offset_se_mm)
    assert _phase_err(fit.phase_deg, D_PHASE) < max(2.0, 4 * fit.phase_se_deg)
    assert fit.amplitude_se_mm < 0.15 and 0.1 < fit.rms_mm < 0.5
    # At 0.7 R through the mode fits (the paper's figure 16): every shape here is within
    # order 4, so the fits are unbiased and much less noisy than one marker.
    at = cyclic_delta_at(cyc_t, base, hinge_offset_mm=HINGE_MM, r_over_R=0.7)
    s07 = (0.7 * TIP_MM - HINGE_MM) / 1950.0
    f07 = fit_cyclic_sine(at.azimuth_deg, at.delta_mm)
    assert at.r_over_R == 0.7 and at.azimuth_index.tolist() == list(range(18))
    assert f07.amplitude_mm == pytest.approx(cyc * D_AMP_TIP * s07, abs=0.15)
    assert _phase_err(f07.phase_deg, D_PHASE) < 2.0
    assert f07.offset_mm == pytest.approx(D_OFFSET * s07, abs=0.1)
    assert np.all(at.delta_se_mm < 0.2)
    json.dumps(f07.to_dict(), allow_nan=False)
    json.dumps(at.to_dict(), allow_nan=False)


def test_papers_smoothing_option_scales_the_1_per_rev_delta() -> None:
    base = flap_session(base_flap, revolutions=5, seed=61, sigma_mm=0.0).table
    cyc_t = flap_session(cyclic_flap(1.0), revolutions=5, seed=62, sigma_mm=0.0).table
    raw = cyclic_delta_per_marker(cyc_t, base)[17]
    smooth = cyclic_delta_per_marker(cyc_t, base, smooth_azimuths_per_rev=18)[17]
    a_raw = fit_cyclic_sine(raw.azimuth_deg, raw.delta_mm).amplitude_mm
    a_smooth = fit_cyclic_sine(smooth.azimuth_deg, smooth.delta_mm).amplitude_mm
    assert a_smooth / a_raw == pytest.approx(float(smoothing_gain(1, 18)), abs=1e-12)  # 0.960
    with pytest.raises(FitError, match="incomplete_series"):
        cyclic_delta_per_marker(cyc_t.select(cyc_t.azimuth_index != 3), base, smooth_azimuths_per_rev=18)
