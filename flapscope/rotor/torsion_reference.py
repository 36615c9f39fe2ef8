"""The reference session's section pitch per torsion station (flapscope.rotor.torsion_table).

:func:`reference_means`: per station and azimuth, the mean over the revolutions (2-sigma
rejection) of the pitch and of the pitch-axis point; :func:`reference_laws`: per station, the
pitch against azimuth to 1/rev fitted to every sample, the reference the twist is taken
against (flapscope.rotor.torsion_table says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.rotor.stats import sigma_clip
from flapscope.rotor.torsion import SectionSamples

F64 = NDArray[np.float64]


def reference_means(
    reference: SectionSamples, k_sigma: float
) -> dict[tuple[int, int], tuple[float, float, float, F64, F64, int]]:
    """Per (station, azimuth index): mean theta, its standard uncertainty and degrees of freedom,
    the mean pitch-axis point (3,) and its standard uncertainty (3,), and the revolutions used."""
    out: dict[tuple[int, int], tuple[float, float, float, F64, F64, int]] = {}
    keys = np.column_stack([reference.station, reference.azimuth_index])
    if keys.size == 0:
        return out
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    for g in range(uniq.shape[0]):
        idx = np.flatnonzero(inverse == g)
        c = sigma_clip(reference.theta_deg[idx], k_sigma=k_sigma)
        kept = idx[c.used]
        n = c.n_used
        pts = reference.point_mm[kept]
        pu = pts.std(axis=0, ddof=1) / math.sqrt(n) if n >= 2 else np.full(3, math.nan)
        u = c.se if n >= 2 else math.nan
        out[(int(uniq[g, 0]), int(uniq[g, 1]))] = (c.mean, u, float(n - 1), pts.mean(axis=0), pu, n)
    return out


@dataclass(frozen=True)
class _Law:
    """A station's reference pitch law theta(psi) = c0 + c1 cos psi + c2 sin psi with its covariance."""

    coef: F64
    cov: F64
    dof: int

    def at(self, psi_deg: float) -> tuple[float, float]:
        p = math.radians(psi_deg)
        x = np.array([1.0, math.cos(p), math.sin(p)])
        return float(x @ self.coef), float(math.sqrt(max(float(x @ self.cov @ x), 0.0)))


def reference_laws(
    reference: SectionSamples, *, azimuths_per_rev: int, azimuth0_deg: float
) -> dict[int, _Law]:
    """Per station: the reference's section pitch against azimuth to 1/rev, by least squares on
    every sample (those past 4 robust sigmas of the law dropped, as the time laws do); none for a
    station seen at fewer than 3 azimuths or with no degree of freedom left."""
    out: dict[int, _Law] = {}
    for st in np.unique(reference.station):
        sel = reference.station == st
        psi = np.radians(azimuth0_deg + reference.azimuth_index[sel] * (360.0 / azimuths_per_rev))
        theta = reference.theta_deg[sel]
        if np.unique(reference.azimuth_index[sel]).size < 3 or theta.size < 4:
            continue
        x = np.column_stack([np.ones_like(psi), np.cos(psi), np.sin(psi)])
        keep = np.ones(theta.size, dtype=bool)
        for _ in range(5):
            coef, *_ = np.linalg.lstsq(x[keep], theta[keep], rcond=None)
            res = theta - x @ coef
            scale = 1.4826 * float(np.median(np.abs(res[keep] - np.median(res[keep]))))
            new = np.abs(res) <= 4.0 * scale if scale > 0.0 else keep
            if np.array_equal(new, keep) or new.sum() < 4:
                break
            keep = new
        coef, *_ = np.linalg.lstsq(x[keep], theta[keep], rcond=None)
        dof = int(keep.sum()) - 3
        if dof < 1 or np.linalg.cond(x[keep]) > 1e6:
            continue
        r = theta[keep] - x[keep] @ coef
        cov = np.linalg.inv(x[keep].T @ x[keep]) * float(r @ r) / dof
        out[int(st)] = _Law(np.asarray(coef, dtype=np.float64), np.asarray(cov, dtype=np.float64), dof)
    return out
