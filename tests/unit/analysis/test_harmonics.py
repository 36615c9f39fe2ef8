"""Time laws: harmonic fits to raw samples, the spectrum, and the paper's smoothed free-sine variant."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.flap_data import flap_session

from flapscope.analysis.harmonics import (
    amplitude_spectrum,
    fit_harmonics,
    fit_marker_law,
    marker_series,
    max_harmonic,
)
from flapscope.analysis.paper_law import fit_free_sines, moving_average_3, smoothing_gain
from flapscope.rotor.errors import FitError

M = 18
# A law like the paper's Fig. 14 at the tip, with exaggerated 2/rev and 3/rev so that a
# 2 % tolerance is at least 3.6 standard errors (see test_raw_fit_meets_the_issue_targets).
AMP = {1: 10.0, 2: 8.0, 3: 6.0, 4: 1.0, 5: 0.4}
PHASE = {1: 35.0, 2: -120.0, 3: 170.0, 4: 60.0, 5: -10.0}
OFFSET = 90.0


def law(psi_deg: np.ndarray) -> np.ndarray:
    p = np.radians(psi_deg)
    return OFFSET + sum(AMP[k] * np.sin(k * p + np.radians(PHASE[k])) for k in AMP)


def _phase_err(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_noise_free_law_is_recovered_exactly() -> None:
    psi = np.arange(3 * M) * 20.0 + 5.0
    fit = fit_harmonics(psi, law(psi), azimuths_per_rev=M)
    assert len(fit.harmonics) == max_harmonic(M) == 8
    assert fit.offset_mm == pytest.approx(OFFSET, abs=1e-10)
    for k in range(1, 9):
        h = fit.harmonic(k)
        assert h.amplitude_mm == pytest.approx(AMP.get(k, 0.0), abs=1e-10)
        if k in AMP:
            assert _phase_err(h.phase_deg, PHASE[k]) < 1e-9
    assert fit.rms_mm < 1e-10 and fit.cond == pytest.approx(np.sqrt(2.0), rel=1e-9)
    assert np.allclose(fit.evaluate(psi), law(psi), atol=1e-10)


def test_raw_fit_meets_the_issue_targets() -> None:
    # 100 revolutions, 1.0 mm noise per sample (the paper's repeat scatter is 0.8 to
    # 1.5 mm): amplitude standard error sigma sqrt(2 / N) = 0.034 mm. Targets from issue 4:
    # amplitudes within 2 % (checked where 2 % is >= 3.6 standard errors: 1/rev to
    # 3/rev), phases within 2 deg (all with A >= 1 mm: se <= 2 deg / 5.8); the small
    # ones (1 and 0.4 mm) within 4 standard errors.
    res = flap_session(lambda r, p, k: law(p) * (r / 2040.0), revolutions=100, seed=41, sigma_mm=1.0)
    fit = fit_marker_law(res.samples, 17, azimuths_per_rev=M)
    # Every raw sample, minus gross outliers beyond 4 robust sigmas (none expected here).
    assert fit.marker_id == 17 and fit.n_samples + fit.n_rejected == 1800 and fit.n_rejected <= 2
    for k, a in AMP.items():
        h = fit.harmonic(k)
        if a >= 5.0:
            assert abs(h.amplitude_mm / a - 1.0) < 0.02, (k, h.amplitude_mm)
        assert abs(h.amplitude_mm - a) < 4.0 * h.amplitude_se_mm, (k, h.amplitude_mm, h.amplitude_se_mm)
        if a >= 1.0:
            assert _phase_err(h.phase_deg, PHASE[k]) < 2.0, (k, h.phase_deg)
        # The standard error is what theory says, sigma sqrt(2 / N), within 5 %.
        assert h.amplitude_se_mm == pytest.approx(np.sqrt(2.0 / fit.n_samples), rel=0.05)
    assert 0.95 < fit.rms_mm < 1.05
    json.dumps(fit.to_dict(), allow_nan=False)


def test_standard_errors_describe_the_scatter() -> None:
    # 150 sets of 100 revolutions of 1.0 mm noise: the z-scores of amplitude and phase
    # errors have unit spread (within 15 %: 150 trials estimate a spread to 6 %).
    rng = np.random.default_rng(5)
    psi = np.tile(np.arange(M) * 20.0, 100)
    za, zp = [], []
    for _ in range(150):
        fit = fit_harmonics(psi, law(psi) + rng.standard_normal(psi.size), azimuths_per_rev=M)
        h = fit.harmonic(2)
        za.append((h.amplitude_mm - AMP[2]) / h.amplitude_se_mm)
        zp.append(((h.phase_deg - PHASE[2] + 180.0) % 360.0 - 180.0) / h.phase_se_deg)
    assert 0.85 < float(np.std(za)) < 1.15 and 0.85 < float(np.std(zp)) < 1.15
    assert abs(float(np.mean(za))) < 0.25


def test_gross_outliers_are_dropped_from_the_raw_fit() -> None:
    res = flap_session(lambda r, p, k: law(p), revolutions=40, seed=43, sigma_mm=1.0)
    s = res.samples
    dirty = s.flap_mm.copy()
    hit = np.flatnonzero(s.marker_id == 5)[[3, 50, 200, 401, 650]]
    dirty[hit] += 50.0  # mismatched markers, say
    from flapscope.rotor.flap import FlapSamples

    bad = FlapSamples(s.revolution, s.azimuth_index, s.marker_id, s.r_mm, dirty, s.used)
    clean_fit = fit_marker_law(s, 5, azimuths_per_rev=M)
    fit = fit_marker_law(bad, 5, azimuths_per_rev=M)
    assert fit.n_rejected >= 5 and abs(fit.n_rejected - clean_fit.n_rejected - 5) <= 2
    # The same law as without the outliers, to a small fraction of a standard error (the
    # robust scale, hence the borderline samples kept, may differ by one or two).
    for k in AMP:
        h = fit.harmonic(k)
        assert h.amplitude_mm == pytest.approx(
            clean_fit.harmonic(k).amplitude_mm, abs=0.2 * h.amplitude_se_mm
        )
    plain = fit_marker_law(bad, 5, azimuths_per_rev=M, reject_k_sigma=None)
    assert plain.n_rejected == 0 and plain.rms_mm > 2.0 * fit.rms_mm


def test_papers_smoothing_scales_harmonics_and_raw_fit_does_not() -> None:
    assert float(smoothing_gain(1, M)) == pytest.approx(0.9598, abs=5e-5)  # "0.96 at 1/rev"
    assert float(smoothing_gain(4, M)) == pytest.approx(0.4491, abs=5e-5)  # "0.45 at 4/rev"
    psi = np.arange(5 * M) * 20.0
    for k in range(1, 9):
        pure = 3.0 * np.sin(k * np.radians(psi) + 0.7)
        smooth = fit_harmonics(psi, moving_average_3(pure), azimuths_per_rev=M).harmonic(k)
        raw = fit_harmonics(psi, pure, azimuths_per_rev=M).harmonic(k)
        # Circular averaging of whole revolutions: exactly the gain, no phase shift where
        # the gain is positive; it is 0 at 6/rev (wiped out) and negative at 7 and 8/rev
        # (inverted: the phase turns by 180 deg).
        g = float(smoothing_gain(k, M))
        assert smooth.amplitude_mm / 3.0 == pytest.approx(abs(g), abs=1e-12)
        if abs(g) > 1e-9:
            assert _phase_err(smooth.phase_deg, np.degrees(0.7) + (0.0 if g > 0 else 180.0)) < 1e-9
        assert raw.amplitude_mm == pytest.approx(3.0, abs=1e-12)
    assert moving_average_3(np.arange(5.0), mode="valid").tolist() == [1.0, 2.0, 3.0]


def test_papers_free_sine_fit_reproduces_its_method_and_its_bias() -> None:
    res = flap_session(lambda r, p, k: law(p), revolutions=50, seed=42, sigma_mm=1.0)
    series = marker_series(res.samples, 9, azimuths_per_rev=M)
    assert series.flap_mm.size == 50 * M and series.dropped_revolutions == ()
    fit = fit_free_sines(moving_average_3(series.flap_mm), azimuths_per_rev=M, n_terms=3)
    assert fit.initial_per_rev == (1.0, 2.0, 3.0)
    for t, k in zip(fit.terms, (1, 2, 3), strict=True):
        # Free frequencies come back at whole harmonics (to 1e-3 per rev over 50 revolutions)
        # and the amplitudes carry the smoothing's gain (0.96, 0.85, 0.67), within 2 %.
        assert t.per_rev == pytest.approx(k, abs=1e-3)
        assert t.amplitude_mm == pytest.approx(AMP[k] * float(smoothing_gain(k, M)), rel=0.02)
        assert _phase_err(t.phase_deg, PHASE[k]) < 2.0  # the series starts at psi = 0
    raw = fit_harmonics(series.psi_deg, series.flap_mm, azimuths_per_rev=M)
    assert raw.harmonic(3).amplitude_mm == pytest.approx(AMP[3], rel=0.02)
    assert fit.rms_mm < 2.0 and np.isclose(fit.evaluate(0), fit.mean_mm + sum(
        t.amplitude_mm * np.sin(np.radians(t.phase_deg)) for t in fit.terms))  # fmt: skip


def test_spectrum_puts_harmonics_on_their_bins() -> None:
    psi = np.arange(20 * M) * 20.0
    spec = amplitude_spectrum(law(psi), azimuths_per_rev=M)
    for k, a in AMP.items():
        j = int(np.flatnonzero(np.isclose(spec.per_rev, k))[0])
        assert spec.amplitude_mm[j] == pytest.approx(a, abs=1e-10)
    j1 = int(np.flatnonzero(np.isclose(spec.per_rev, 1.0))[0])
    assert spec.omega_over_pi[j1] == pytest.approx(2.0 / 18.0)  # the paper's 0.11111 pi
    assert spec.amplitude_mm[0] == pytest.approx(0.0, abs=1e-10)  # mean removed
    assert spec.amplitude_mm.sum() == pytest.approx(sum(AMP.values()), abs=1e-9)


def test_failures_are_typed() -> None:
    psi = np.arange(M) * 20.0
    with pytest.raises(FitError) as e1:
        fit_harmonics(psi, law(psi), azimuths_per_rev=M, n_harmonics=9)
    assert e1.value.reason == "aliased"
    with pytest.raises(FitError) as e2:
        fit_harmonics(psi[:5], law(psi[:5]), azimuths_per_rev=M, n_harmonics=3)
    assert e2.value.reason == "too_few_points"
    res = flap_session(lambda r, p, k: law(p), revolutions=3, seed=1, sigma_mm=0.5)
    s = res.samples
    gap = s.select(~((s.revolution == 1) & (s.azimuth_index == 4)))
    series = marker_series(gap, 3, azimuths_per_rev=M)
    assert series.revolutions.tolist() == [0, 2] and series.dropped_revolutions == (1,)
    with pytest.raises(FitError, match="incomplete_series"):
        marker_series(gap.select(gap.revolution == 1), 3, azimuths_per_rev=M)


def test_a_rejection_that_does_not_settle_keeps_its_last_fits_samples() -> None:
    """Cauchy-tailed samples over three revolutions, 4-sigma rejection with a budget: in these
    four draws (found by search) the rejection still moves after its last round; the law, its
    residuals and its revolution columns must be of the same samples (the budget's cluster
    factor was given one more or fewer: an IndexError in `flapscope process` on the paper
    campaign at 3 revolutions). Every fit counts each sample once, used or rejected, and its
    budget holds a finite 95 % interval."""
    m, n_rev = 18, 3
    psi = np.tile(np.arange(m) * 20.0, n_rev)
    col = np.repeat(np.arange(n_rev), m)
    for seed in (260, 299, 521, 539):
        h = np.random.default_rng(seed).standard_t(1, psi.size) * 0.1
        fit = fit_harmonics(
            psi, h, azimuths_per_rev=m, reject_k_sigma=4.0, revolution_column=col, n_revolutions=n_rev
        )
        assert fit.n_samples + fit.n_rejected == psi.size, seed
        assert fit.n_rejected > 0 and fit.errors is not None, seed
        assert fit.offset_u95_mm is not None and np.isfinite(fit.offset_u95_mm), seed
