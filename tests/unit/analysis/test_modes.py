"""Flap mode fits: exact on exact data, the same as an independent solution, honest on noise."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.flap_data import HINGE_MM, RADII_MM, TIP_MM, flap_session

from flapscope.analysis.modes import ModeFitFailure, bootstrap_mode, fit_mode, fit_modes
from flapscope.rotor.flap import FlapSamples
from flapscope.rotor.stats import sigma_clip

X = RADII_MM / TIP_MM
X_H = HINGE_MM / TIP_MM
# h(x) = (x - x_h) q(x): a quartic through zero at the hinge, tip flap about 64 mm.
Q = np.array([40.0, 30.0, -20.0, 15.0])
A_TRUE = np.polynomial.polynomial.polymul([-X_H, 1.0], Q)


def _h(x: np.ndarray) -> np.ndarray:
    return np.asarray(np.polynomial.polynomial.polyval(x, A_TRUE))


def _substitution(x: np.ndarray, h: np.ndarray, order: int, w: np.ndarray | None = None) -> np.ndarray:
    """Independent solution: h = (x - x_h) q(x), q of degree order-1, by weighted lstsq."""
    b = np.vander(x, order, increasing=True) * (x - X_H)[:, None]
    sw = np.ones_like(x) if w is None else np.sqrt(w)
    q = np.linalg.lstsq(b * sw[:, None], h * sw, rcond=None)[0]
    return np.asarray(np.polynomial.polynomial.polymul([-X_H, 1.0], q))


def test_noise_free_coefficients_are_exact() -> None:
    fit = fit_mode(X, _h(X), hinge_r_over_R=X_H)
    # Exact data: the only error is rounding through a scaled KKT of condition about 3e3.
    assert np.linalg.norm(fit.coefficients - A_TRUE) / np.linalg.norm(A_TRUE) < 1e-9
    assert abs(fit.evaluate(X_H)) < 1e-12 * np.linalg.norm(A_TRUE)
    assert fit.rms_mm < 1e-9 and fit.dof == 17 - 4 and fit.order == 4
    assert fit.cond < 1e4


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
@pytest.mark.parametrize("weighted", [False, True])
def test_kkt_agrees_with_an_independent_solution_on_noisy_data(order: int, weighted: bool) -> None:
    rng = np.random.default_rng(order)
    h = _h(X) + 0.5 * rng.standard_normal(X.size)
    sig = 0.3 + 0.4 * rng.random(X.size) if weighted else None
    fit = fit_mode(X, h, hinge_r_over_R=X_H, order=order, sigma_mm=sig)
    ref = _substitution(X, h, order, None if sig is None else 1.0 / sig**2)
    # Both are the exact constrained least-squares solution; they differ by rounding only
    # (condition numbers up to 2e5 at order 6).
    assert np.linalg.norm(fit.coefficients - ref) / np.linalg.norm(ref) < 1e-9
    assert abs(fit.evaluate(X_H)) < 1e-10 * np.linalg.norm(ref)  # the constraint holds exactly


def test_noisy_coefficients_within_their_standard_errors() -> None:
    # 300 noise realisations at sigma 0.5 mm (a flap table's row uncertainty): the fitted
    # coefficients scatter as coef_cov says (within 15 %), and every coefficient of each
    # fit lies within 4.5 of its standard errors of the truth.
    rng = np.random.default_rng(7)
    coefs, ses = [], []
    for _ in range(300):
        fit = fit_mode(X, _h(X) + 0.5 * rng.standard_normal(X.size), hinge_r_over_R=X_H)
        coefs.append(fit.coefficients)
        ses.append(np.sqrt(np.diag(fit.coef_cov)))
        assert np.all(np.abs(fit.coefficients - A_TRUE) < 4.5 * ses[-1])
    emp = np.std(coefs, axis=0, ddof=1)
    assert np.allclose(emp, np.sqrt(np.mean(np.square(ses), axis=0)), rtol=0.15)
    # The fitted curve itself is far better determined than its monomial coefficients.
    fit = fit_mode(X, _h(X) + 0.5 * rng.standard_normal(X.size), hinge_r_over_R=X_H)
    assert abs(fit.evaluate(0.7) - _h(np.array(0.7))) < 4.5 * fit.evaluate_se(0.7)[0]
    assert fit.evaluate_se(0.7)[0] < 0.3


def test_failures_are_typed() -> None:
    with pytest.raises(ModeFitFailure, match="needs 5") as e1:
        fit_mode(X[:4], _h(X[:4]), hinge_r_over_R=X_H)
    assert e1.value.reason == "too_few_points"
    fit_mode(X[:5], _h(X[:5]), hinge_r_over_R=X_H)  # p + 1 distinct radii is enough
    with pytest.raises(ModeFitFailure, match="too_few_points"):
        fit_mode(np.repeat(X[:3], 5), np.repeat(_h(X[:3]), 5), hinge_r_over_R=X_H)  # repeats do not count
    with pytest.raises(ModeFitFailure) as e2:
        fit_mode(X, _h(X), hinge_r_over_R=X_H, cond_max=1e3)
    assert e2.value.reason == "ill_conditioned"
    with pytest.raises(ModeFitFailure) as e3:
        fit_mode(X, _h(X), hinge_r_over_R=X_H, sigma_mm=np.zeros(X.size))
    assert e3.value.reason == "bad_weights"


def _one_azimuth(rng: np.random.Generator, revolutions: int) -> FlapSamples:
    """One azimuth's samples: every marker in every revolution, 1.0 mm Gaussian noise."""
    n = X.size
    flap = np.tile(_h(X), revolutions) + rng.standard_normal(n * revolutions)
    return FlapSamples(
        revolution=np.repeat(np.arange(revolutions), n),
        azimuth_index=np.zeros(n * revolutions, dtype=np.int64),
        marker_id=np.tile(np.arange(1, n + 1), revolutions),
        r_mm=np.tile(RADII_MM, revolutions),
        flap_mm=flap,
        used=np.ones(n * revolutions, dtype=bool),
    )


def test_bootstrap_over_revolutions_measures_the_estimators_scatter() -> None:
    # Truth by Monte Carlo: 300 independent sessions of 30 revolutions, each marker's
    # 2-sigma clipped mean (as the flap table), then the mode fit: the coefficients'
    # actual scatter. The bootstrap of ONE session must estimate it: averaged over 8
    # sessions (each bootstrap also varies with its data set's own scatter, +-15 %) the
    # bootstrap std agrees within 20 %.
    rng = np.random.default_rng(3)
    coefs = []
    for _ in range(300):
        s = _one_azimuth(rng, 30)
        means = [sigma_clip(s.flap_mm[s.marker_id == m]).mean for m in range(1, X.size + 1)]
        coefs.append(fit_mode(X, means, hinge_r_over_R=X_H).coefficients)
    truth = np.std(coefs, axis=0, ddof=1)
    boots = []
    for i in range(8):
        std, n_ok = bootstrap_mode(
            _one_azimuth(rng, 30), tip_radius_mm=TIP_MM, hinge_r_over_R=X_H, n_boot=200, seed=i
        )
        assert n_ok == 200
        boots.append(std)
    assert np.allclose(np.mean(boots, axis=0), truth, rtol=0.2)
    # Deterministic for a seed.
    one = _one_azimuth(np.random.default_rng(9), 30)
    a, _ = bootstrap_mode(one, tip_radius_mm=TIP_MM, hinge_r_over_R=X_H, n_boot=50, seed=1)
    b, _ = bootstrap_mode(one, tip_radius_mm=TIP_MM, hinge_r_over_R=X_H, n_boot=50, seed=1)
    assert np.array_equal(a, b)


def test_bootstrap_is_each_replicate_fitted_alone() -> None:
    """The bootstrap fits its replicates in groups that kept the same markers (one linear
    operator a group): the same standard deviations as fitting each replicate alone with
    fit_mode (to 1e-9 relative: the operator's normal form against the augmented solve), with
    six markers, two of them in the first revolution only and one missing from the first two
    (several groups), so that the replicates without the first revolution keep 4 markers and
    cannot fit an order-4 mode: skipped, as alone."""
    from flapscope.analysis.modes import _clipped_means

    rng = np.random.default_rng(5)
    s = _one_azimuth(rng, 6)
    drop = (
        (s.marker_id > 6)
        | ((s.marker_id >= 5) & (s.revolution > 0))
        | ((s.marker_id == 3) & (s.revolution < 2))
    )
    keep = ~drop
    s = FlapSamples(s.revolution[keep], s.azimuth_index[keep], s.marker_id[keep], s.r_mm[keep],
                    s.flap_mm[keep], s.used[keep])  # fmt: skip
    got, n_ok = bootstrap_mode(s, tip_radius_mm=TIP_MM, hinge_r_over_R=X_H, n_boot=300, seed=4)
    # Alone: the same draws (default_rng(seed), one multinomial a replicate), each fitted by itself.
    revs, r_idx = np.unique(s.revolution, return_inverse=True)
    mids, m_idx = np.unique(s.marker_id, return_inverse=True)
    values = np.zeros((revs.size, mids.size))
    present = np.zeros((revs.size, mids.size))
    values[r_idx, m_idx] = s.flap_mm
    present[r_idx, m_idx] = 1.0
    x = np.array([s.r_mm[m_idx == j].mean() for j in range(mids.size)]) / TIP_MM
    draws = np.random.default_rng(4).multinomial(revs.size, np.full(revs.size, 1 / revs.size), size=300)
    means, n_kept = _clipped_means(values, draws[:, :, None] * present[None], k_sigma=2.0, max_iter=1)
    alone = []
    for b in range(300):
        have = n_kept[b] > 0
        try:
            alone.append(fit_mode(x[have], means[b, have], hinge_r_over_R=X_H).coefficients)
        except ModeFitFailure:
            continue
    assert 150 <= n_ok == len(alone) < 300  # some replicates lost too many markers to fit
    assert np.allclose(got, np.std(alone, axis=0, ddof=1), rtol=1e-9, atol=0)


def test_fit_modes_over_a_session() -> None:
    res = flap_session(lambda r, p, k: _h(r / TIP_MM) * (1 + 0.05 * np.cos(np.radians(p))), revolutions=8,
                       seed=4, sigma_mm=0.5)  # fmt: skip
    table = res.table
    keep = ~((table.azimuth_index == 5) & (table.marker_id > 3))  # azimuth 5 keeps 3 markers only
    modes = fit_modes(table.select(keep), hinge_offset_mm=HINGE_MM, samples=res.samples, n_boot=50, seed=2)
    assert [f.azimuth_index for f in modes.fits] == [i for i in range(18) if i != 5]
    assert "too_few_points" in modes.failures[5]
    f0 = modes.at(0)
    assert f0.azimuth_deg == 0.0 and f0.n_boot == 50 and f0.coef_boot_std is not None
    # The tip flap at psi = 0 is 1.05 * h(tip); rows carry 0.5/sqrt(8) mm noise each.
    assert abs(f0.evaluate(1.0) - 1.05 * _h(np.array(1.0))) < 1.0
    assert 0.08 < f0.rms_mm < 0.3
    weighted = fit_modes(table, hinge_offset_mm=HINGE_MM, weighted=True, n_boot=0)
    assert len(weighted.fits) == 18 and weighted.fits[0].weighted and weighted.fits[0].coef_boot_std is None
    json.dumps(modes.to_dict(), allow_nan=False)
    with pytest.raises(KeyError, match="azimuth index 5"):
        modes.at(5)
    # In mm units of r the coefficients are a_k / R^k and give the same curve.
    b = f0.coefficients_mm_units(TIP_MM)
    assert np.polynomial.polynomial.polyval(1500.0, b) == pytest.approx(float(f0.evaluate(1500.0 / TIP_MM)))


def test_order_is_a_parameter_and_lower_orders_are_stiffer() -> None:
    # On a quartic mode with 0.02 mm noise, order 3 leaves a systematic misfit (0.052 mm
    # RMS on exact data) well above the noise; orders 4 and 5 fit to the noise level.
    rng = np.random.default_rng(11)
    h = _h(X) + 0.02 * rng.standard_normal(X.size)
    rms = {p: fit_mode(X, h, hinge_r_over_R=X_H, order=p).rms_mm for p in (3, 4, 5)}
    assert rms[3] > 0.045 and rms[4] < 0.025 and rms[5] < 0.025


def test_fifth_order_is_less_stable_between_repeats_than_fourth() -> None:
    """The paper's finding: order 5 fits no better than order 4 but wanders between repeats.
    Over 40 draws of 0.02 mm noise on the quartic mode, the tip value scatters 0.034 mm at
    order 5 against 0.022 mm at order 4 (measured, ratio 1.52); bound: ratio > 1.2."""
    rng = np.random.default_rng(5)
    tips: dict[int, list[float]] = {4: [], 5: []}
    for _ in range(40):
        h = _h(X) + 0.02 * rng.standard_normal(X.size)
        for p in (4, 5):
            tips[p].append(float(fit_mode(X, h, hinge_r_over_R=X_H, order=p).evaluate(1.0)))
    assert float(np.std(tips[5])) > 1.2 * float(np.std(tips[4]))


@pytest.mark.parametrize("max_iter", [1, 3, None])
def test_vectorised_clipping_is_sigma_clip(max_iter: int | None) -> None:
    # The bootstrap's vectorised rejection is the flap table's rule, sample for sample:
    # with each revolution drawn once (or twice: a multiset), the same means.
    from flapscope.analysis.modes import _clipped_means

    rng = np.random.default_rng(8)
    values = rng.standard_normal((25, 6))
    values[3, 2] += 9.0
    draws = rng.integers(0, 3, size=(4, 25)).astype(float)
    draws[0] = 1.0
    means, n = _clipped_means(values, np.repeat(draws[:, :, None], 6, axis=2), k_sigma=2.0, max_iter=max_iter)
    for b in range(4):
        for j in range(6):
            multiset = np.repeat(values[:, j], draws[b].astype(int))
            c = sigma_clip(multiset, max_iter=max_iter)
            assert means[b, j] == pytest.approx(c.mean, abs=1e-12) and n[b, j] == c.n_used
