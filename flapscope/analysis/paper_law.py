"""The paper's time-law variant (its section 2.2), kept to reproduce its figures.

The paper smooths a marker's flap series with a 3-point moving average (its equation
14), removes the mean, reads the FFT, and fits a sum of sines with free frequencies,
h(n) = sum_k b_k sin(w_k n + phi_k) (its equation 15), by nonlinear least squares over
m whole revolutions. Two things to know (METHOD.md step 8):

- the moving average scales the k/rev harmonic by (1 + 2 cos(2 pi k / M)) / 3
  (:func:`smoothing_gain`: 0.960 at 1/rev, 0.449 at 4/rev, 0 at 6/rev and negative,
  i.e. inverted, at 7 and 8/rev for M = 18), so the fitted amplitudes are biased low;
  :func:`flapscope.analysis.harmonics.fit_harmonics` on the raw samples is not;
- the true frequencies are whole multiples of the rotor frequency, so freeing them only
  adds parameters.

Here n counts samples from 0 at the series' first sample (the paper counts from 1), so
with a series that starts at azimuth index 0, w_k n = k (psi - azimuth0) for a k/rev term.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from flapscope.analysis.harmonics import amplitude_spectrum
from flapscope.rotor.errors import FitError


def smoothing_gain(k: ArrayLike, azimuths_per_rev: int) -> NDArray[np.float64]:
    """The 3-point moving average's gain on the k/rev harmonic: (1 + 2 cos(2 pi k / M)) / 3."""
    kk = np.asarray(k, dtype=np.float64)
    return np.asarray((1.0 + 2.0 * np.cos(2.0 * np.pi * kk / azimuths_per_rev)) / 3.0, dtype=np.float64)


def moving_average_3(
    series_mm: ArrayLike, *, mode: Literal["circular", "valid"] = "circular"
) -> NDArray[np.float64]:
    """The paper's h'_i = (h_{i-1} + h_i + h_{i+1}) / 3 over an evenly spaced (N,) series.

    ``circular`` (default) wraps the ends around, which for a series of whole
    revolutions joins the last azimuth to the first, its true neighbour: the output has
    N samples and a periodic signal is scaled exactly by :func:`smoothing_gain`.
    ``valid`` drops the two end samples (N - 2 samples, aligned with input 1..N-2).
    """
    x = np.asarray(series_mm, dtype=np.float64).ravel()
    if x.size < 3:
        raise FitError("too_few_points", f"a 3-point average needs at least 3 samples, got {x.size}")
    if mode == "circular":
        return np.asarray((np.roll(x, 1) + x + np.roll(x, -1)) / 3.0, dtype=np.float64)
    if mode == "valid":
        return np.asarray((x[:-2] + x[1:-1] + x[2:]) / 3.0, dtype=np.float64)
    raise ValueError(f"mode must be 'circular' or 'valid', got {mode!r}")


@dataclass(frozen=True)
class SineTerm:
    """b sin(w n + phi): amplitude_mm b >= 0, omega_rad_per_sample w, phase_deg phi in (-180, 180],
    per_rev = w M / (2 pi)."""

    amplitude_mm: float
    omega_rad_per_sample: float
    phase_deg: float
    per_rev: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SineTerm:
        """The term :meth:`to_dict` wrote."""
        return cls(
            float(data["amplitude_mm"]),
            float(data["omega_rad_per_sample"]),
            float(data["phase_deg"]),
            float(data["per_rev"]),
        )


@dataclass(frozen=True)
class FreeSineFit:
    """The paper's free-frequency sum of sines fitted to a mean-removed series.

    terms: sorted by amplitude, largest first; mean_mm: the mean removed before fitting;
    rms_mm: RMS residual; n_samples; nfev; initial_per_rev: the FFT peaks it started from.
    """

    terms: tuple[SineTerm, ...]
    mean_mm: float
    rms_mm: float
    n_samples: int
    nfev: int
    initial_per_rev: tuple[float, ...]

    def evaluate(self, n: ArrayLike) -> NDArray[np.float64]:
        """The fitted series (mean added back) at sample numbers n (0 = first sample)."""
        nn = np.asarray(n, dtype=np.float64)
        out = np.full(nn.shape, self.mean_mm)
        for t in self.terms:
            out = out + t.amplitude_mm * np.sin(t.omega_rad_per_sample * nn + np.radians(t.phase_deg))
        return np.asarray(out, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": "h(n) = mean + sum_k b_k sin(w_k n + phi_k), n = 0..N-1 samples",
            "terms": [t.to_dict() for t in self.terms],
            "mean_mm": self.mean_mm,
            "rms_mm": self.rms_mm,
            "n_samples": self.n_samples,
            "nfev": self.nfev,
            "initial_per_rev": list(self.initial_per_rev),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FreeSineFit:
        """The fit :meth:`to_dict` wrote (``model`` is a description, not read)."""
        return cls(
            terms=tuple(SineTerm.from_dict(t) for t in data["terms"]),
            mean_mm=float(data["mean_mm"]),
            rms_mm=float(data["rms_mm"]),
            n_samples=int(data["n_samples"]),
            nfev=int(data["nfev"]),
            initial_per_rev=tuple(float(v) for v in data["initial_per_rev"]),
        )


def _peaks(amp: NDArray[np.float64]) -> NDArray[np.intp]:
    """Local maxima of a spectrum (bins > 0), strongest first."""
    a = np.concatenate([[-np.inf], amp, [-np.inf]])
    idx = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))
    idx = idx[idx > 0]
    return idx[np.argsort(-amp[idx], kind="stable")]


def fit_free_sines(
    series_mm: ArrayLike,
    *,
    azimuths_per_rev: int,
    n_terms: int | None = None,
    peak_fraction: float = 0.05,
    max_terms: int | None = None,
) -> FreeSineFit:
    """The paper's sum of sines with free amplitudes, frequencies and phases (its equation 15).

    series_mm: (N,) evenly spaced samples (smooth them first with
    :func:`moving_average_3` to follow the paper). The mean is removed; the initial
    frequencies are the FFT's strongest local peaks: ``n_terms`` of them, or (None) all
    with at least ``peak_fraction`` of the strongest's amplitude, at most ``max_terms``
    (default floor((M - 1) / 2)). Then scipy's Levenberg-Marquardt. Raises FitError
    ``too_few_points`` when there are fewer than 3 samples a term plus one, and
    ``no_convergence`` when the solver fails.
    """
    x = np.asarray(series_mm, dtype=np.float64).ravel()
    cap = (azimuths_per_rev - 1) // 2 if max_terms is None else int(max_terms)
    spec = amplitude_spectrum(x, azimuths_per_rev=azimuths_per_rev)
    peaks = _peaks(spec.amplitude_mm)
    if n_terms is None:
        strongest = float(spec.amplitude_mm[peaks[0]]) if peaks.size else 0.0
        peaks = peaks[spec.amplitude_mm[peaks] >= peak_fraction * strongest][:cap]
    else:
        peaks = peaks[: int(n_terms)]
    if peaks.size == 0 or float(spec.amplitude_mm[peaks[0]]) == 0.0:
        raise FitError("too_few_points", "the series has no spectral peak to start a sine from")
    if x.size < 3 * peaks.size + 1:
        raise FitError("too_few_points", f"{x.size} samples cannot fit {peaks.size} free sines")
    mean = float(x.mean())
    y = x - mean
    n = np.arange(x.size, dtype=np.float64)
    raw = np.fft.rfft(y)
    p0 = []
    for j in peaks:
        # b sin(w n + phi) = b cos(w n + phi - pi/2): the FFT phase is phi - pi/2.
        p0 += [
            float(spec.amplitude_mm[j]),
            2.0 * np.pi * float(j) / x.size,
            float(np.angle(raw[j])) + np.pi / 2,
        ]
    p0_arr = np.array(p0)

    def residuals(p: NDArray[np.float64]) -> NDArray[np.float64]:
        b, w, ph = p[0::3], p[1::3], p[2::3]
        return np.asarray(np.sin(np.outer(n, w) + ph) @ b - y, dtype=np.float64)

    def jacobian(p: NDArray[np.float64]) -> NDArray[np.float64]:
        # d/db sin(w n + ph) = sin(.), d/dw = b n cos(.), d/dph = b cos(.): exact, where
        # differences cost 3 residuals a parameter and are good to 1e-8.
        b, w, ph = p[0::3], p[1::3], p[2::3]
        arg = np.outer(n, w) + ph
        c = np.cos(arg) * b
        jac = np.empty((n.size, p.size))
        jac[:, 0::3], jac[:, 1::3], jac[:, 2::3] = np.sin(arg), c * n[:, None], c
        return jac

    res = least_squares(
        residuals, p0_arr, jac=jacobian, method="lm", xtol=1e-12, ftol=1e-12, max_nfev=200 * p0_arr.size
    )
    if not res.success or not np.all(np.isfinite(res.x)):
        raise FitError("no_convergence", f"the free-sine fit did not converge: {res.message}")
    terms = []
    for b, w, ph in res.x.reshape(-1, 3):
        if b < 0.0:
            b, ph = -b, ph + np.pi
        if w < 0.0:  # b sin(-w n + ph) = b sin(w n + pi - ph)
            w, ph = -w, np.pi - ph
        phase = float(np.degrees(np.angle(np.exp(1j * ph))))
        terms.append(SineTerm(float(b), float(w), phase, float(w * azimuths_per_rev / (2.0 * np.pi))))
    terms.sort(key=lambda t: -t.amplitude_mm)
    return FreeSineFit(
        terms=tuple(terms),
        mean_mm=mean,
        rms_mm=float(np.sqrt(np.mean(res.fun**2))),
        n_samples=int(x.size),
        nfev=int(res.nfev),
        initial_per_rev=tuple(float(j * azimuths_per_rev / x.size) for j in peaks),
    )
