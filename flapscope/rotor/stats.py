"""Robust averaging of repeated samples: the paper's k-sigma rejection, with an honest standard error.

Rejecting samples more than k standard deviations from the mean (the paper's section
3.2, k = 2) makes the mean a *skipped mean*. Its variance is larger than sigma^2 / n:
the kept set moves with the estimated centre, which feeds back into the centre. For
Gaussian samples its asymptotic variance is sigma^2 / (n D) with
D = P(|x| < c) - 2 c phi(c) and c the rejection threshold in units of sigma:

- one pass at 2 sigma (the paper): c = 2, D = 0.739: 1.35 times the plain mean's
  variance, and the kept samples' std is 0.88 sigma;
- iterated to convergence: the threshold shrinks to the fixed point c = 1.41, D = 0.425:
  2.35 times, with the kept std 0.71 sigma.

So the default here is the paper's single pass, and :class:`ClippedMean.se` is the
sandwich standard error of the skipped mean, sqrt(sum_kept (x - m)^2) / (n D), with c
estimated from the data (the threshold over the Gaussian-consistent sigma of the kept
samples), rather than std / sqrt(n_used), which understates it by about 20 % (single
pass) to 40 % (converged). The formula is asymptotic: for Gaussian samples and a single
pass (Monte Carlo, 3000 trials) it overstates the true standard error by about 35 % at
n = 10, 22 % at n = 20 and 7 % at n = 100 revolutions, i.e. it errs on the safe side.
Where no pass can reject anything (n <= 5 samples at k = 2: none can lie more than
(n - 1) / sqrt(n) standard deviations from the mean) the estimator is the plain mean and
se is std / sqrt(n) exactly. With Student's t at n_used - 1 degrees of freedom the 95 %
interval mean +- t se then holds the true mean 95.0-95.5 % of the time for n = 2-6 and
94-96 % for n = 10-100 (Monte Carlo, 6000 Gaussian trials each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class ClippedMean:
    """Mean and scatter of the samples kept by :func:`sigma_clip`.

    used: (n,) bool mask over the input samples. std: sample standard deviation (ddof 1)
    of the kept samples (0.0 when one is kept). se: standard error of the mean (see the
    module docstring; std / sqrt(n_used) when no rejection pass ran). threshold: the
    last rejection distance from the mean, in the samples' unit (inf when no pass ran).
    """

    mean: float
    std: float
    se: float
    n_used: int
    n_rejected: int
    used: NDArray[np.bool_]
    iterations: int
    threshold: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe; an infinite threshold (no rejection pass) becomes None."""
        return {
            "mean": self.mean,
            "std": self.std,
            "se": self.se,
            "n_used": self.n_used,
            "n_rejected": self.n_rejected,
            "used": [bool(u) for u in self.used],
            "iterations": self.iterations,
            "threshold": self.threshold if math.isfinite(self.threshold) else None,
        }


def _truncated_sd(c: float) -> float:
    """The standard deviation of a unit Gaussian truncated to [-c, c]."""
    p = math.erf(c / math.sqrt(2.0))
    phi = math.exp(-0.5 * c * c) / math.sqrt(2.0 * math.pi)
    return math.sqrt(max(1.0 - 2.0 * c * phi / p, 0.0))


def _threshold_in_sigma(ratio: float) -> float | None:
    """c solving c = ratio * truncated_sd(c): the threshold in units of the parent sigma.

    ``ratio`` is the threshold over the kept samples' std. No root (None) when
    ratio <= sqrt(3), i.e. the kept samples are flatter than any truncated Gaussian.
    """
    if not ratio > _SQRT3 * (1.0 + 1e-9):
        return None
    lo, hi = 1e-9, ratio
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if mid - ratio * _truncated_sd(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def sigma_clip(
    values: ArrayLike,
    *,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
) -> ClippedMean:
    """The mean of ``values`` after k-sigma rejection around the mean.

    Each pass computes the mean and the sample standard deviation (ddof 1) of the samples
    still kept and drops those more than ``k_sigma`` standard deviations from the mean.
    ``max_iter=1`` (default) is the paper's single pass; a larger number repeats passes
    until none is dropped; None iterates to convergence (see the module docstring for
    what that costs). Fewer than three samples are never clipped, and a pass that would
    leave fewer than two is not applied.

    values: (n,) float, any unit; n >= 1 (ValueError otherwise).
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("sigma_clip: no samples")
    if not np.all(np.isfinite(v)):
        raise ValueError("sigma_clip: samples contain NaN or infinite values")
    if k_sigma <= 0.0:
        raise ValueError(f"sigma_clip: k_sigma must be positive, got {k_sigma}")
    if max_iter is not None and max_iter < 0:
        raise ValueError(f"sigma_clip: max_iter must be >= 0 or None, got {max_iter}")
    used = np.ones(v.size, dtype=np.bool_)
    iterations = 0
    threshold = math.inf
    limit = max_iter if max_iter is not None else v.size
    while iterations < limit and int(used.sum()) >= 3:
        kept = v[used]
        mean = float(kept.mean())
        std = float(kept.std(ddof=1))
        if std == 0.0:
            break
        new_used = used & (np.abs(v - mean) <= k_sigma * std)
        iterations += 1
        if int(new_used.sum()) < 2:
            break
        threshold = k_sigma * std
        if np.array_equal(new_used, used):
            break
        used = new_used
    kept = v[used]
    n = int(kept.size)
    mean = float(kept.mean())
    std = float(kept.std(ddof=1)) if n >= 2 else 0.0
    se = std / math.sqrt(n)
    # No sample of n can lie more than (n - 1) / sqrt(n) sample deviations from the mean
    # (n <= 5 at 2 sigma): no pass can reject, the estimator is the plain mean and
    # std / sqrt(n) is its exact standard error (with n - 1 degrees of freedom). The
    # sandwich below would read the untouched sample as a truncated one and overstate
    # it by 37-50 % (intervals that hold the truth 98-99 % of the time instead of 95 %).
    impossible = (v.size - 1) / math.sqrt(v.size) <= k_sigma
    if math.isfinite(threshold) and std > 0.0 and not impossible:
        c = _threshold_in_sigma(threshold / std)
        if c is not None:
            d = n / v.size - 2.0 * c * math.exp(-0.5 * c * c) / math.sqrt(2.0 * math.pi)
            if d > 0.1:
                se = math.sqrt(float(np.sum((kept - mean) ** 2))) / (v.size * d)
    return ClippedMean(
        mean=mean,
        std=std,
        se=se,
        n_used=n,
        n_rejected=int(v.size - n),
        used=used,
        iterations=iterations,
        threshold=threshold,
    )
