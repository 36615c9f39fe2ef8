"""One marker's flap as an evenly spaced series of whole revolutions, and its amplitude spectrum.

The paper's Fig. 13 (METHOD.md step 8): the series the spectrum and the paper's free-sine
fit are made from, and its one-sided FFT amplitude spectrum. (The harmonic fit itself,
with its uncertainty and noise floor, is :mod:`flapscope.analysis.harmonics`.)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.rotor._util import float_list, int_list
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapSamples


@dataclass(frozen=True)
class Series:
    """One marker's flap as an evenly spaced series of whole revolutions.

    flap_mm (m * M,): revolution by revolution, azimuth index 0..M-1 each;
    revolutions (m,): which; dropped_revolutions: those left out for missing azimuths.
    """

    flap_mm: NDArray[np.float64]
    revolutions: NDArray[np.int64]
    azimuths_per_rev: int
    azimuth0_deg: float
    dropped_revolutions: tuple[int, ...]

    @property
    def psi_deg(self) -> NDArray[np.float64]:
        """Rotor azimuth of each sample (deg, growing by 360 each revolution)."""
        n = np.arange(self.flap_mm.size)
        return np.asarray(self.azimuth0_deg + n * (360.0 / self.azimuths_per_rev), dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {
            "flap_mm": float_list(self.flap_mm),
            "revolutions": int_list(self.revolutions),
            "azimuths_per_rev": self.azimuths_per_rev,
            "azimuth0_deg": self.azimuth0_deg,
            "dropped_revolutions": list(self.dropped_revolutions),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Series:
        """The series :meth:`to_dict` wrote."""
        return cls(
            flap_mm=np.array(data["flap_mm"], dtype=np.float64),
            revolutions=np.array(data["revolutions"], dtype=np.int64),
            azimuths_per_rev=int(data["azimuths_per_rev"]),
            azimuth0_deg=float(data["azimuth0_deg"]),
            dropped_revolutions=tuple(int(r) for r in data["dropped_revolutions"]),
        )


def marker_series(
    samples: FlapSamples, marker_id: int, *, azimuths_per_rev: int, azimuth0_deg: float = 0.0
) -> Series:
    """One marker's samples (rejected ones included, as the paper's raw series) as whole revolutions.

    A revolution lacking any azimuth (or holding one twice) is dropped and listed.
    Raises FitError ``incomplete_series`` when no revolution is complete.
    """
    sel = samples.marker_id == marker_id
    revs = samples.revolution[sel]
    az = samples.azimuth_index[sel]
    h = samples.flap_mm[sel]
    kept, dropped, rows = [], [], []
    for rev in np.unique(revs):
        idx = np.flatnonzero(revs == rev)
        if sorted(az[idx].tolist()) != list(range(azimuths_per_rev)):
            dropped.append(int(rev))
            continue
        kept.append(int(rev))
        rows.append(h[idx[np.argsort(az[idx])]])
    if not kept:
        raise FitError(
            "incomplete_series", f"marker {marker_id}: no revolution has all {azimuths_per_rev} azimuths"
        )
    return Series(
        flap_mm=np.concatenate(rows),
        revolutions=np.array(kept, dtype=np.int64),
        azimuths_per_rev=azimuths_per_rev,
        azimuth0_deg=float(azimuth0_deg),
        dropped_revolutions=tuple(dropped),
    )


@dataclass(frozen=True)
class Spectrum:
    """One-sided amplitude spectrum of a mean-removed series (the paper's Fig. 13).

    per_rev (B,): frequency in harmonics of the rotor frequency; omega_over_pi (B,): the
    normalised digital angular frequency over pi (1/rev is 2/M, 0.1111 for M = 18);
    amplitude_mm (B,): a sinusoid of amplitude A at a bin frequency shows as A.
    """

    per_rev: NDArray[np.float64]
    omega_over_pi: NDArray[np.float64]
    amplitude_mm: NDArray[np.float64]
    n_samples: int
    azimuths_per_rev: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "per_rev": float_list(self.per_rev),
            "omega_over_pi": float_list(self.omega_over_pi),
            "amplitude_mm": float_list(self.amplitude_mm),
            "n_samples": self.n_samples,
            "azimuths_per_rev": self.azimuths_per_rev,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Spectrum:
        """The spectrum :meth:`to_dict` wrote."""
        return cls(
            per_rev=np.array(data["per_rev"], dtype=np.float64),
            omega_over_pi=np.array(data["omega_over_pi"], dtype=np.float64),
            amplitude_mm=np.array(data["amplitude_mm"], dtype=np.float64),
            n_samples=int(data["n_samples"]),
            azimuths_per_rev=int(data["azimuths_per_rev"]),
        )


def amplitude_spectrum(series_mm: ArrayLike, *, azimuths_per_rev: int) -> Spectrum:
    """The one-sided FFT amplitude spectrum of an evenly spaced (N,) series after removing its mean.

    Amplitudes are |X_j| * 2 / N (|X_0| / N at 0 and at the Nyquist bin of an even N).
    With whole revolutions (N = m M) the rotor harmonics fall on bins j = k m exactly.
    Raises FitError ``too_few_points`` for N < 4.
    """
    x = np.asarray(series_mm, dtype=np.float64).ravel()
    if x.size < 4:
        raise FitError("too_few_points", f"a spectrum needs at least 4 samples, got {x.size}")
    n = x.size
    spec = np.fft.rfft(x - x.mean())
    amp = np.abs(spec) * 2.0 / n
    amp[0] /= 2.0
    if n % 2 == 0:
        amp[-1] /= 2.0
    bins = np.arange(spec.size, dtype=np.float64)
    return Spectrum(
        per_rev=bins * azimuths_per_rev / n,
        omega_over_pi=2.0 * bins / n,
        amplitude_mm=amp,
        n_samples=n,
        azimuths_per_rev=azimuths_per_rev,
    )
