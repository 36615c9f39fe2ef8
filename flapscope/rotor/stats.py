"""Robust averaging of repeated samples: the paper's k-sigma rejection, made explicit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class ClippedMean:
    """Mean and scatter of the samples kept by :func:`sigma_clip`.

    ``used`` is a (n,) bool mask over the input samples; ``std`` is the sample standard
    deviation (ddof 1) of the kept samples, 0.0 when a single sample is kept.
    """

    mean: float
    std: float
    n_used: int
    n_rejected: int
    used: NDArray[np.bool_]
    iterations: int


def sigma_clip(
    values: ArrayLike,
    *,
    k_sigma: float = 2.0,
    max_iter: int | None = None,
) -> ClippedMean:
    """The mean of ``values`` after iterated k-sigma rejection around the mean.

    Each pass computes the mean and the sample standard deviation (ddof 1) of the samples
    still kept and drops those more than ``k_sigma`` standard deviations from the mean;
    passes repeat until none is dropped, or ``max_iter`` passes (None: to convergence).
    ``max_iter=1`` is the paper's single pass (its section 3.2). Rejection stops rather
    than keep fewer than two samples; fewer than three samples are never clipped.
    Iterating a 2-sigma clip to convergence on Gaussian data keeps about 84 % of it (the
    fixed point is at about 1.41 sigma of the parent distribution).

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
    limit = max_iter if max_iter is not None else v.size
    while iterations < limit and int(used.sum()) >= 3:
        kept = v[used]
        mean = float(kept.mean())
        std = float(kept.std(ddof=1))
        if std == 0.0:
            break
        new_used = used & (np.abs(v - mean) <= k_sigma * std)
        iterations += 1
        if int(new_used.sum()) < 2 or np.array_equal(new_used, used):
            break
        used = new_used
    kept = v[used]
    n = int(kept.size)
    return ClippedMean(
        mean=float(kept.mean()),
        std=float(kept.std(ddof=1)) if n >= 2 else 0.0,
        n_used=n,
        n_rejected=int(v.size - n),
        used=used,
        iterations=iterations,
    )
