"""The paper's k-sigma rejection and the standard error of the mean it leaves."""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.rotor.stats import sigma_clip


def test_single_pass_drops_the_outlier() -> None:
    # mean 19.17, std 39.8: 100 is 80.8 from the mean, more than 2 sigma = 79.7.
    c = sigma_clip([1.0, 2.0, 3.0, 4.0, 5.0, 100.0])
    assert (c.n_used, c.n_rejected, c.iterations) == (5, 1, 1)
    assert c.mean == pytest.approx(3.0, abs=1e-12)
    assert c.std == pytest.approx(np.std([1, 2, 3, 4, 5], ddof=1), abs=1e-12)
    assert c.used.tolist() == [True] * 5 + [False]


def test_small_and_bad_inputs() -> None:
    one = sigma_clip([4.0])
    assert (one.mean, one.std, one.se, one.n_used) == (4.0, 0.0, 0.0, 1)
    two = sigma_clip([1.0, 3.0], max_iter=None)  # two samples are never clipped
    assert (two.n_used, two.mean) == (2, 2.0)
    flat = sigma_clip([2.0] * 5)
    assert (flat.std, flat.se, flat.n_rejected) == (0.0, 0.0, 0)
    with pytest.raises(ValueError, match="NaN"):
        sigma_clip([1.0, np.nan])
    with pytest.raises(ValueError, match="no samples"):
        sigma_clip([])


def test_standard_error_is_honest_and_iterating_costs_precision() -> None:
    # 1500 trials of 100 unit-Gaussian samples (100 revolutions, like the paper). Theory:
    # the single-pass 2-sigma skipped mean has sd sqrt(1.354 / n) = 0.116 (Monte Carlo
    # 0.111 at n = 100), iterated to convergence sqrt(2.35 / n) = 0.153 (MC 0.136); a
    # plain mean would have 0.100. The reported se must match the spread it claims
    # within -5 %/+15 % (it is asymptotic, on the safe side); std / sqrt(n_used) would
    # understate it by about 20 %.
    rng = np.random.default_rng(2024)
    x = rng.standard_normal((1500, 100))
    once = [sigma_clip(row) for row in x]
    conv = [sigma_clip(row, max_iter=None) for row in x]
    sd_once = float(np.std([c.mean for c in once]))
    sd_conv = float(np.std([c.mean for c in conv]))
    se_once = float(np.sqrt(np.mean([c.se**2 for c in once])))
    se_conv = float(np.sqrt(np.mean([c.se**2 for c in conv])))
    naive = float(np.sqrt(np.mean([c.std**2 / c.n_used for c in once])))
    assert 0.95 < se_once / sd_once < 1.15, (se_once, sd_once)
    assert 0.95 < se_conv / sd_conv < 1.15, (se_conv, sd_conv)
    assert naive / sd_once < 0.85
    assert sd_conv > 1.1 * sd_once
    # Kept fractions: 95.4 % for one pass at 2 sigma; about 88 % at convergence for n = 100.
    assert np.mean([c.n_used for c in once]) == pytest.approx(95.5, abs=0.7)
    assert np.mean([c.n_used for c in conv]) == pytest.approx(88.0, abs=1.5)
