"""Building the parts of flapscope.uncertainty: type A factors from scatter and from a fit's
clusters, the calibration's basis, and the first-order errors of amplitudes and phases with
the noise floor of a (cos, sin) pair.

Re-exported by :mod:`flapscope.uncertainty`; the budget's algebra is there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from flapscope.uncertainty.budget import LEVEL, Errors, Part

F64 = NDArray[np.float64]


def amplitude_phase_errors(a: ArrayLike, b: ArrayLike, errors: Errors) -> tuple[Errors, Errors]:
    """The errors of A = hypot(a, b) (mm) and phi = atan2(a, b) (deg) from a (2m,) vector's errors.

    ``errors`` is over (a_1, b_1, a_2, b_2, ...): m pairs of the cos and sin components of
    a cos x + b sin x = A sin(x + phi); first order (delta method). Where A = 0 the phase's
    error is unknown.
    """
    av = np.atleast_1d(np.asarray(a, dtype=np.float64))
    bv = np.atleast_1d(np.asarray(b, dtype=np.float64))
    m = av.size
    if errors.n != 2 * m:
        raise ValueError(f"amplitude_phase_errors: {m} pairs need a vector of {2 * m}, got {errors.n}")
    amp = np.hypot(av, bv)
    ga = np.zeros((m, 2 * m))
    gp = np.zeros((m, 2 * m))
    ok = amp > 0.0
    idx = np.arange(m)
    safe = np.where(ok, amp, 1.0)
    ga[idx, 2 * idx] = np.where(ok, av / safe, 0.0)
    ga[idx, 2 * idx + 1] = np.where(ok, bv / safe, 0.0)
    # phi = atan2(a, b): dphi/da = b / A^2, dphi/db = -a / A^2 (radians), in degrees.
    gp[idx, 2 * idx] = np.where(ok, np.degrees(bv / safe**2), 0.0)
    gp[idx, 2 * idx + 1] = np.where(ok, np.degrees(-av / safe**2), 0.0)
    amp_err = errors.linear(ga)
    ph_err = errors.linear(gp)
    if not np.all(ok):
        ph_err = Errors(
            ph_err.n,
            tuple(Part(p.name, p.kind, p.source, p.factor, p.dof, p.unknown | ~ok) for p in ph_err.parts),
        )
    return amp_err, ph_err


def noise_floor(sigma: ArrayLike, dof: ArrayLike, level: float = LEVEL) -> F64:
    """The amplitude that noise alone exceeds with probability 1 - level, for a (cos, sin) pair of
    standard uncertainty ``sigma`` each: sqrt(2 F(2, dof; level)) sigma (dof inf: sqrt(chi2_2) sigma,
    2.448 sigma at 95 %). NaN where dof < 1."""
    s = np.asarray(sigma, dtype=np.float64)
    d = np.broadcast_to(np.asarray(dof, dtype=np.float64), s.shape)
    out = np.full(s.shape, np.nan)
    fin = np.isfinite(d) & (d >= 1.0)
    out[fin] = np.sqrt(2.0 * stats.f.ppf(level, 2, d[fin])) * s[fin]
    inf = np.isinf(d) & (d > 0)
    out[inf] = np.sqrt(stats.chi2.ppf(level, 2)) * s[inf]
    return out


def calibration_basis(matrix: ArrayLike) -> F64:
    """L (P, P') with L L' = Sigma_p: the calibration covariance's principal directions,
    each scaled to one standard deviation (eigenvalues below 1e-14 of the largest dropped)."""
    cov = np.asarray(matrix, dtype=np.float64)
    cov = 0.5 * (cov + cov.T)
    w, v = np.linalg.eigh(cov)
    keep = w > 1e-14 * max(float(w.max(initial=0.0)), 1e-300)
    return np.asarray(v[:, keep] * np.sqrt(w[keep]), dtype=np.float64)


def scatter_factor(
    columns: Iterable[NDArray[np.int64]],
    values: Iterable[NDArray[np.float64]],
    n_columns: int,
    *,
    inflation: Iterable[float] | None = None,
    groups: ArrayLike | None = None,
) -> tuple[F64, F64, NDArray[np.bool_]]:
    """The type A factor of means over revolutions: (factor (n, n_columns + u), dof (n,), unknown (n,)).

    Per estimate i: ``columns[i]`` the revolution columns of its kept samples (distinct),
    ``values[i]`` the samples; row i holds (x_r - mean) / sqrt(m (m - 1)) at each sample's
    column (times ``inflation[i]``, the clipped mean's standard error over the plain one),
    so that row i's norm is the mean's standard error and the rows' products the sample
    covariances of the means. dof m - 1; unknown where m < 2.

    An estimate of one sample (m = 1) has no scatter of its own: it is unknown, and stays
    so in its own budget. With ``groups`` ((n,) keys: estimates that share a scatter, as a
    marker's rows at every azimuth), each such estimate gets the pooled standard deviation
    of its group's known estimates (over sqrt(m)) in a column of its own, after the
    revolutions' (u of them), with the pooled dof (GUM 4.2.4, a pooled estimate of the same
    scatter): what is computed from it (:meth:`Errors.linear`: a fit, a smoothing) is then
    known; without a known estimate in its group it has none, and whatever uses it is
    unknown.
    """
    cols = list(columns)
    vals = list(values)
    infl = [1.0] * len(cols) if inflation is None else list(inflation)
    n = len(cols)
    lonely = [i for i, x in enumerate(vals) if x.size < 2]
    extra = len(lonely) if groups is not None else 0
    factor = np.zeros((n, n_columns + extra))
    dof = np.zeros(n)
    unknown = np.zeros(n, dtype=np.bool_)
    for i, (c, x, s) in enumerate(zip(cols, vals, infl, strict=True)):
        m = x.size
        dof[i] = m - 1
        if m < 2:
            unknown[i] = True
            continue
        factor[i, c] = (x - x.mean()) / math.sqrt(m * (m - 1)) * s
    if groups is not None and lonely:
        g = np.asarray(groups)
        for k, i in enumerate(lonely):
            mates = [j for j in np.flatnonzero(g == g[i]) if not unknown[j]]
            nu = float(sum(vals[j].size - 1 for j in mates))
            if nu < 1.0:
                continue
            pooled = sum(float(np.sum((vals[j] - vals[j].mean()) ** 2)) for j in mates) / nu
            factor[i, n_columns + k] = math.sqrt(pooled / max(vals[i].size, 1)) * infl[i]
            dof[i] = nu
    return factor, dof, unknown


def cluster_factor(
    influence: ArrayLike, residuals: ArrayLike, cluster: ArrayLike, n_columns: int
) -> tuple[F64, float]:
    """The type A factor of a linear least-squares fit whose samples come in clusters (revolutions).

    influence (p, N): the fit's linear map from samples to parameters, (X'X)^-1 X';
    residuals (N,); cluster (N,) int: each sample's column, 0 .. n_columns - 1. Column r of
    the factor is the influence of cluster r's residuals, times sqrt(G / (G - 1)) for the G
    clusters present: F F' is the cluster-robust (CR1) covariance, which, unlike
    s^2 (X'X)^-1, counts what the samples of one revolution share (its coning, its 1/rev);
    with every revolution complete it is the scatter of the per-revolution fits over G.
    Returns (factor (p, n_columns), dof G - 1).
    """
    inf = np.asarray(influence, dtype=np.float64)
    e = np.asarray(residuals, dtype=np.float64)
    c = np.asarray(cluster, dtype=np.int64)
    present = np.unique(c)
    g = int(present.size)
    factor = np.zeros((inf.shape[0], n_columns))
    for r in present:
        sel = c == r
        factor[:, r] = inf[:, sel] @ e[sel]
    if g > 1:
        factor *= math.sqrt(g / (g - 1))
    return factor, float(g - 1)


__all__ = [
    "amplitude_phase_errors",
    "calibration_basis",
    "cluster_factor",
    "noise_floor",
    "scatter_factor",
]
