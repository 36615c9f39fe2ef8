"""Functions of azimuth sampled once a trigger: Fourier series fitted, evaluated and moved.

A blade's flap, flap angle or lag over one revolution is a periodic function of its azimuth
psi, sampled at the M trigger azimuths (every 360 / M deg, from the blade's own first
azimuth). :func:`fit_periodic` fits y(psi) = c_0 + sum_k (c_k cos k psi + s_k sin k psi) by
linear least squares. With every azimuth of the grid and ``kmax`` None it takes every
harmonic the grid holds (k < M / 2, and the cosine of k = M / 2 about the grid's first
azimuth when M is even): M coefficients through M samples, so the series passes through
every sample and is the trigonometric interpolation of them, exact for any function with
no harmonic above M / 2. That is how a blade's values at its own azimuths are read at
another blade's (the blades of a B-blade rotor are 360 / B deg apart, which is a whole
number of trigger steps only when B divides M). With azimuths missing it takes the
harmonics the samples can determine (k <= (n - 1) / 2, no Nyquist term): a least-squares fit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.rotor._util import float_list
from flapscope.rotor.errors import FitError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PeriodicFit:
    """y(psi) = offset + sum_k (cos_k cos k psi + sin_k sin k psi) [+ nyquist cos(N (psi - psi_n))].

    cos, sin: (K,) coefficients of k = 1..K; nyquist: the coefficient of the k = N = M / 2
    cosine about ``nyquist_phase_deg`` (0 without one); rms: residual RMS (0 when the series
    interpolates); n: samples fitted.
    """

    offset: float
    cos: F64
    sin: F64
    nyquist: float = 0.0
    nyquist_k: int = 0
    nyquist_phase_deg: float = 0.0
    rms: float = 0.0
    n: int = 0

    @property
    def kmax(self) -> int:
        return int(self.cos.size)

    def harmonic(self, k: int) -> tuple[float, float]:
        """(cos_k, sin_k) of harmonic k (0, 0 beyond the fit's; k = 0: (offset, 0))."""
        if k == 0:
            return self.offset, 0.0
        if k <= self.kmax:
            return float(self.cos[k - 1]), float(self.sin[k - 1])
        return 0.0, 0.0

    def evaluate(self, psi_deg: ArrayLike) -> F64:
        """y at azimuths ``psi_deg`` (any shape), deg."""
        psi = np.radians(np.asarray(psi_deg, dtype=np.float64))
        out = np.full(psi.shape, self.offset, dtype=np.float64)
        for k in range(1, self.kmax + 1):
            out = out + self.cos[k - 1] * np.cos(k * psi) + self.sin[k - 1] * np.sin(k * psi)
        if self.nyquist_k:
            out = out + self.nyquist * np.cos(self.nyquist_k * (psi - np.radians(self.nyquist_phase_deg)))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "offset": self.offset,
            "cos": float_list(self.cos),
            "sin": float_list(self.sin),
            "nyquist": self.nyquist,
            "nyquist_k": self.nyquist_k,
            "nyquist_phase_deg": self.nyquist_phase_deg,
            "rms": self.rms,
            "n": self.n,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PeriodicFit:
        return cls(
            float(data["offset"]),
            np.array(data["cos"], dtype=np.float64),
            np.array(data["sin"], dtype=np.float64),
            float(data.get("nyquist", 0.0)),
            int(data.get("nyquist_k", 0)),
            float(data.get("nyquist_phase_deg", 0.0)),
            float(data.get("rms", 0.0)),
            int(data.get("n", 0)),
        )


def _design(psi_rad: F64, kmax: int, nyquist_k: int, nyquist_phase: float) -> F64:
    cols = [np.ones_like(psi_rad)]
    for k in range(1, kmax + 1):
        cols += [np.cos(k * psi_rad), np.sin(k * psi_rad)]
    if nyquist_k:
        cols.append(np.cos(nyquist_k * (psi_rad - nyquist_phase)))
    return np.stack(cols, axis=1)


def fit_periodic(
    psi_deg: ArrayLike,
    values: ArrayLike,
    *,
    per_rev: int,
    kmax: int | None = None,
) -> PeriodicFit:
    """The Fourier series of (n,) ``values`` at azimuths ``psi_deg`` (deg) of a grid of
    ``per_rev`` azimuths a revolution (see the module docstring).

    ``kmax``: the highest harmonic (None: all the samples hold, interpolating a full grid).
    Raises FitError ``too_few_points`` for no sample, ``degenerate`` when the azimuths repeat
    so that the harmonics asked for cannot be told apart.
    """
    psi = np.asarray(psi_deg, dtype=np.float64).ravel()
    y = np.asarray(values, dtype=np.float64).ravel()
    if psi.size != y.size:
        raise ValueError(f"fit_periodic: {psi.size} azimuths but {y.size} values")
    keep = np.isfinite(y)
    psi, y = psi[keep], y[keep]
    n = int(y.size)
    if n == 0:
        raise FitError("too_few_points", "no sample to fit a function of azimuth to")
    distinct = np.unique(np.round(np.mod(psi, 360.0), 9)).size
    full = distinct >= per_rev
    top = (per_rev - 1) // 2 if full else (distinct - 1) // 2
    k = top if kmax is None else min(int(kmax), top)
    nyq = per_rev // 2 if (kmax is None and full and per_rev % 2 == 0) else 0
    phase = float(np.radians(psi[int(np.argmin(np.mod(psi, 360.0)))])) if nyq else 0.0
    a = _design(np.radians(psi), k, nyq, phase)
    coef, _, rank, _ = np.linalg.lstsq(a, y, rcond=None)
    if rank < a.shape[1]:
        raise FitError(
            "degenerate", f"{distinct} distinct azimuths cannot determine {a.shape[1]} coefficients"
        )
    resid = y - a @ coef
    return PeriodicFit(
        offset=float(coef[0]),
        cos=np.asarray(coef[1 : 2 * k + 1 : 2], dtype=np.float64),
        sin=np.asarray(coef[2 : 2 * k + 1 : 2], dtype=np.float64),
        nyquist=float(coef[-1]) if nyq else 0.0,
        nyquist_k=nyq,
        nyquist_phase_deg=float(np.degrees(phase)),
        rms=float(np.sqrt(np.mean(resid**2))),
        n=n,
    )


#: The flap-angle harmonics a blade's cone and 1/rev are read from: up to 3/rev (fewer when
#: azimuths are missing), so that 2/rev and 3/rev flap does not leak into them.
FLAP_HARMONICS = 3


def flap_harmonics(psi_deg: ArrayLike, beta_deg: ArrayLike, *, per_rev: int) -> PeriodicFit:
    """beta(psi) = beta0 + beta1c cos psi + beta1s sin psi + ... up to :data:`FLAP_HARMONICS`."""
    return fit_periodic(psi_deg, beta_deg, per_rev=per_rev, kmax=FLAP_HARMONICS)


__all__ = ["FLAP_HARMONICS", "PeriodicFit", "fit_periodic", "flap_harmonics"]
