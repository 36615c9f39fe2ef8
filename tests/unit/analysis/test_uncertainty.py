"""The budget's own arithmetic (flapscope.uncertainty), each figure against an independent one:
Student's t from tables, Welch-Satterthwaite by hand, the parts' algebra against the covariance
it stands for, amplitude and phase and the noise floor against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.uncertainty import (
    CALIBRATION,
    REFERENCE,
    SCATTER,
    Errors,
    Part,
    amplitude_phase_errors,
    calibration_basis,
    cluster_factor,
    combine,
    coverage_factor,
    expand,
    noise_floor,
    scatter_factor,
    welch_satterthwaite,
)


def test_coverage_factors_are_students_t() -> None:
    # Two-sided 95 %: t(1) 12.706, t(3) 3.182, t(10) 2.228 (any table); the normal's 1.960.
    k = coverage_factor([1.0, 3.0, 10.0, np.inf, 0.0, np.nan])
    assert k[:4] == pytest.approx([12.706, 3.182, 2.228, 1.960], abs=1e-3)
    assert np.isnan(k[4]) and np.isnan(k[5])  # too few observations: unknown, never a number
    assert expand(0.5, 3.0)[()] == pytest.approx(1.591, abs=1e-3)


def test_welch_satterthwaite_by_hand() -> None:
    # u = (0.3, 0.4), nu = (4, 9): (0.09 + 0.16)^2 / (0.0081 / 4 + 0.0256 / 9) = 12.84.
    nu = welch_satterthwaite(np.array([[0.3], [0.4]]), np.array([[4.0], [9.0]]))
    assert nu[0] == pytest.approx(0.0625 / (0.0081 / 4 + 0.0256 / 9), rel=1e-12)
    # A type B part (inf) adds to u, not to the denominator: more dof than the A part alone.
    nu_b = welch_satterthwaite(np.array([[0.3], [0.4]]), np.array([[4.0], [np.inf]]))
    assert nu_b[0] == pytest.approx(0.0625 / (0.0081 / 4), rel=1e-12)
    assert combine([0.3, 0.4]) == pytest.approx(0.5)


def _two_part_errors(rng: np.random.Generator) -> Errors:
    a = Part.type_a(f"{SCATTER}:s", rng.normal(size=(5, 4)), 3.0)
    r = Part.type_a(f"{REFERENCE}:r", rng.normal(size=(5, 3)), 2.0, source=REFERENCE)
    b = Part.type_b("calibration:c", rng.normal(size=(5, 6)) * 0.1)
    return Errors(5, (a, r, b))


def test_the_parts_algebra_is_the_covariance_it_stands_for() -> None:
    rng = np.random.default_rng(1)
    x = _two_part_errors(rng)
    cov = x.covariance()
    w = rng.normal(size=(2, 5))
    y = x.linear(w)
    assert y.covariance() == pytest.approx(w @ cov @ w.T, rel=1e-12)
    # x - x' where x' shares only the reference and calibration: those cancel, the scatters add.
    other = Errors(5, (Part.type_a(f"{SCATTER}:other", rng.normal(size=(5, 4)), 3.0), x.parts[1], x.parts[2]))
    d = x.add(other, sign=-1.0)
    assert d.covariance() == pytest.approx(x.parts[0].factor @ x.parts[0].factor.T
                                           + other.parts[0].factor @ other.parts[0].factor.T)  # fmt: skip
    assert {p.name for p in d.parts} == {
        f"{SCATTER}:s",
        f"{SCATTER}:other",
        f"{REFERENCE}:r",
        "calibration:c",
    }
    stacked = Errors.stack([x.select([0, 1]), x.select([4])])
    assert stacked.covariance() == pytest.approx(cov[np.ix_([0, 1, 4], [0, 1, 4])], rel=1e-12)
    # The budget: u the root of the diagonal, A and B apart, WS dof, t, U95, what dominates.
    b = x.budget()
    assert b.u == pytest.approx(np.sqrt(np.diag(cov)), rel=1e-12)
    assert b.u_b == pytest.approx(np.sqrt(np.diag(x.covariance(kind="B"))), rel=1e-12)
    assert b.u95 == pytest.approx(coverage_factor(b.dof) * b.u, rel=1e-12)
    assert all(d in ("scatter", "reference", "calibration") for d in b.dominant)
    back = Errors.from_dict(x.to_dict())
    assert back.covariance() == pytest.approx(cov) and back.budget().dof == pytest.approx(b.dof)


def test_an_unknown_estimate_makes_whatever_uses_it_unknown() -> None:
    factor, dof, unknown = scatter_factor(
        [np.array([0, 1, 2]), np.array([1])], [np.array([1.0, 1.2, 0.8]), np.array([5.0])], 3
    )
    assert unknown.tolist() == [False, True] and dof.tolist() == [2.0, 0.0]
    x = Errors(2, (Part.type_a("scatter:x", factor, dof, unknown),))
    b = x.budget()
    assert b.u[0] == pytest.approx(np.std([1.0, 1.2, 0.8], ddof=1) / np.sqrt(3))
    assert np.isnan(b.u[1]) and np.isnan(b.u95[1]) and b.dominant[1] is None  # unknown, never 0
    y = x.linear([[1.0, 0.0], [0.5, 0.5]]).budget()
    assert np.isfinite(y.u95[0]) and np.isnan(y.u95[1])


def test_a_combination_keeps_the_dof_of_the_revolutions_it_is_made_of() -> None:
    # 18 estimates of 4 revolutions (3 dof) and one of 3 (2 dof): their mean has about 3.
    rng = np.random.default_rng(2)
    factor = rng.normal(size=(19, 4))
    factor[18, 3] = 0.0
    dof = np.array([3.0] * 18 + [2.0])
    y = Errors(19, (Part.type_a("scatter:x", factor, dof),)).linear(np.full((1, 19), 1 / 19)).budget()
    assert 2.9 < y.dof[0] < 3.0


def test_amplitude_and_phase_against_monte_carlo() -> None:
    # a cos + b sin with (a, b) = (3, 4) mm: A = 5, phi = atan2(3, 4) = 36.87 deg; the pair's
    # errors (a part of 3 columns) sampled 200 000 times; first order holds where A >> u.
    rng = np.random.default_rng(3)
    f = np.array([[0.10, 0.05, 0.0], [0.02, 0.12, 0.04]])
    err = Errors(2, (Part.type_b("calibration:c", f),))
    amp_err, ph_err = amplitude_phase_errors(3.0, 4.0, err)
    z = rng.standard_normal((200_000, 3)) @ f.T
    a, b = 3.0 + z[:, 0], 4.0 + z[:, 1]
    assert amp_err.budget().u[0] == pytest.approx(np.std(np.hypot(a, b)), rel=0.01)
    assert ph_err.budget().u[0] == pytest.approx(np.std(np.degrees(np.arctan2(a, b))), rel=0.01)
    _zero_amp, zero_phase = amplitude_phase_errors(0.0, 0.0, err)
    assert np.isnan(zero_phase.budget().u[0])  # a phase of nothing is unknown


def test_the_noise_floor_is_exceeded_by_noise_five_percent_of_the_time() -> None:
    rng = np.random.default_rng(4)
    sigma = 0.2
    for dof in (np.inf, 4.0):
        floor = float(noise_floor(sigma, dof))
        if np.isinf(dof):
            s_hat = np.full(100_000, sigma)
            assert floor == pytest.approx(2.4477 * sigma, rel=1e-4)
        else:  # the noise's sigma estimated from dof degrees of freedom, as a fit does
            s_hat = sigma * np.sqrt(rng.chisquare(dof, 100_000) / dof)
        amp = np.hypot(*rng.normal(0.0, sigma, (2, 100_000)))
        exceeded = np.mean(amp > floor / sigma * s_hat)
        assert exceeded == pytest.approx(0.05, abs=0.004), (dof, exceeded)


def test_cluster_factor_is_the_scatter_of_the_per_revolution_fits() -> None:
    # 5 revolutions of 18 azimuths, each revolution its own offset and 1/rev: the cluster-robust
    # covariance of the balanced fit is the per-revolution fits' sample covariance over 5.
    rng = np.random.default_rng(5)
    psi = np.radians(np.arange(18) * 20.0)
    x0 = np.column_stack([np.ones(18), np.cos(psi), np.sin(psi)])
    per_rev = []
    ys = []
    for _ in range(5):
        beta = np.array([1.0, 2.0, -1.0]) + rng.normal(0.0, [0.3, 0.2, 0.2])
        y = x0 @ beta + rng.normal(0.0, 0.05, 18)
        ys.append(y)
        per_rev.append(np.linalg.lstsq(x0, y, rcond=None)[0])
    x = np.tile(x0, (5, 1))
    y = np.concatenate(ys)
    influence = np.linalg.pinv(x)
    coef = influence @ y
    factor, dof = cluster_factor(influence, y - x @ coef, np.repeat(np.arange(5), 18), 5)
    assert dof == 4.0
    assert factor @ factor.T == pytest.approx(np.cov(np.array(per_rev).T) / 5, rel=1e-9)


def test_calibration_basis_reproduces_the_covariance() -> None:
    rng = np.random.default_rng(6)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T
    basis = calibration_basis(cov)
    assert basis @ basis.T == pytest.approx(cov, rel=1e-10)
    assert CALIBRATION == "calibration"


def test_welch_satterthwaite_on_two_equal_small_parts_is_a_little_conservative() -> None:
    # The difference of two sessions' means of 4 revolutions each (3 dof, equal scatter): the
    # interval +- t(WS dof) u holds the truth 96.3 % of the time (Welch 1947; Monte Carlo here,
    # 20 000 trials: +-0.3 %), 95.0 % once the dofs are large: what the cyclic fits inherit.
    rng = np.random.default_rng(7)
    held = []
    for _ in range(20_000):
        x, y = rng.normal(size=4), rng.normal(size=4)
        parts = np.array([[x.std(ddof=1) / 2.0], [y.std(ddof=1) / 2.0]])
        u95 = expand(combine(parts), welch_satterthwaite(parts, np.array([[3.0], [3.0]])))[0]
        held.append(abs(x.mean() - y.mean()) <= u95)
    assert 0.957 < float(np.mean(held)) < 0.969


def test_a_fit_draws_on_a_one_revolution_estimate_through_its_groups_pooled_scatter() -> None:
    # Three rows of one marker over 4 revolutions and one of a single revolution: the lone row
    # stays unknown, a mean over all four is known (the lone row's part from the pooled
    # scatter, 9 dof).
    rng = np.random.default_rng(8)
    vals = [rng.normal(size=4) for _ in range(3)] + [np.array([0.3])]
    cols = [np.arange(4)] * 3 + [np.array([2])]
    factor, dof, unknown = scatter_factor(cols, vals, 4, groups=np.array([1, 1, 1, 1]))
    assert factor.shape == (4, 5) and unknown.tolist() == [False, False, False, True]
    pooled = np.sqrt(sum(float(np.sum((v - v.mean()) ** 2)) for v in vals[:3]) / 9.0)
    assert factor[3, 4] == pytest.approx(pooled) and dof[3] == 9.0
    x = Errors(4, (Part.type_a("scatter:x", factor, dof, unknown),))
    assert np.isnan(x.budget().u[3])  # its own uncertainty: unknown
    mean = x.linear(np.full((1, 4), 0.25)).budget()
    known = np.sum(factor[:3, :4].sum(axis=0) ** 2) / 16.0
    assert mean.u[0] == pytest.approx(np.sqrt(known + pooled**2 / 16.0))
    # Without a known row in its group the lone row has nothing to pool: whatever uses it is unknown.
    f2, d2, u2 = scatter_factor(cols, vals, 4, groups=np.array([1, 1, 1, 2]))
    y = Errors(4, (Part.type_a("scatter:y", f2, d2, u2),)).linear(np.full((1, 4), 0.25)).budget()
    assert np.isnan(y.u95[0])
