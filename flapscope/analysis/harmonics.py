"""Time law per marker: rotor harmonics fitted to the raw samples of all revolutions, and the spectrum.

METHOD.md step 8. In steady operation flap is periodic in the revolution, so its
frequencies are whole multiples of the rotor frequency and the fit

    h(psi) = a0 + sum_{k=1..K} (a_k cos k psi + b_k sin k psi)
           = a0 + sum_{k=1..K} A_k sin(k psi + phi_k)

is linear least squares, with A_k = hypot(a_k, b_k) and phi_k = atan2(a_k, b_k) (the
paper's sine form; phase in degrees, in (-180, 180]). psi is rotor azimuth,
azimuth0_deg + i * 360 / M, in the direction of rotation. With M samples a revolution,
K <= floor((M - 1) / 2) (8 for 18 azimuths): higher harmonics alias onto lower ones.
Standard errors come from the residual variance and (X^T X)^-1, propagated to amplitude
and phase to first order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.rotor._util import float_list, int_list
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapSamples


@dataclass(frozen=True)
class Harmonic:
    """One harmonic k of a fit: h_k = a cos k psi + b sin k psi = A sin(k psi + phi).

    a_cos_mm, b_sin_mm, amplitude_mm (A >= 0), phase_deg (phi, in (-180, 180]), and their
    standard errors. phase_se_deg is 180 when the amplitude is zero (phase undefined).
    """

    k: int
    a_cos_mm: float
    b_sin_mm: float
    amplitude_mm: float
    phase_deg: float
    a_cos_se_mm: float
    b_sin_se_mm: float
    amplitude_se_mm: float
    phase_se_deg: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Harmonic:
        """The harmonic :meth:`to_dict` wrote."""
        return cls(int(data["k"]), *(float(data[f.name]) for f in fields(cls)[1:]))


def amplitude_phase(a: float, b: float, cov: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """(A, phi deg, se A, se phi deg) of a cos x + b sin x = A sin(x + phi), given the (2, 2) covariance of (a, b).

    phi = atan2(a, b) in (-180, 180]; first-order error propagation; for A = 0 the phase
    is 0 with standard error 180 deg (undefined).
    """
    amp = float(np.hypot(a, b))
    phase = float(np.degrees(np.arctan2(a, b)))
    if phase <= -180.0:
        phase += 360.0
    va, vb, cab = float(cov[0, 0]), float(cov[1, 1]), float(cov[0, 1])
    if amp == 0.0:
        return 0.0, 0.0, float(np.sqrt(max(0.5 * (va + vb), 0.0))), 180.0
    var_amp = (a * a * va + b * b * vb + 2.0 * a * b * cab) / amp**2
    var_phase = (b * b * va + a * a * vb - 2.0 * a * b * cab) / amp**4
    phase_se = min(float(np.degrees(np.sqrt(max(var_phase, 0.0)))), 180.0)
    return amp, phase, float(np.sqrt(max(var_amp, 0.0))), phase_se


@dataclass(frozen=True)
class HarmonicFit:
    """A harmonic time law fitted to samples h(psi).

    offset_mm (a0) and its se; harmonics k = 1..K; rms_mm: RMS residual of the samples;
    n_samples (used), dof = n - (2K + 1); cond: condition number of the design matrix;
    marker_id when fitted to one marker's samples; n_rejected: samples dropped as gross
    outliers (see ``reject_k_sigma``).
    """

    offset_mm: float
    offset_se_mm: float
    harmonics: tuple[Harmonic, ...]
    rms_mm: float
    n_samples: int
    dof: int
    cond: float
    marker_id: int | None = None
    n_rejected: int = 0

    def evaluate(self, psi_deg: ArrayLike) -> NDArray[np.float64]:
        """The law (mm) at azimuths psi_deg (any shape)."""
        p = np.radians(np.asarray(psi_deg, dtype=np.float64))
        out = np.full(p.shape, self.offset_mm)
        for h in self.harmonics:
            out = out + h.a_cos_mm * np.cos(h.k * p) + h.b_sin_mm * np.sin(h.k * p)
        return np.asarray(out, dtype=np.float64)

    def harmonic(self, k: int) -> Harmonic:
        """Harmonic k (KeyError if not fitted)."""
        for h in self.harmonics:
            if h.k == k:
                return h
        raise KeyError(f"harmonic {k} was not fitted (K = {len(self.harmonics)})")

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": "h = a0 + sum_k A_k sin(k psi + phi_k), psi rotor azimuth (deg)",
            "marker_id": self.marker_id,
            "offset_mm": self.offset_mm,
            "offset_se_mm": self.offset_se_mm,
            "harmonics": [h.to_dict() for h in self.harmonics],
            "rms_mm": self.rms_mm,
            "n_samples": self.n_samples,
            "n_rejected": self.n_rejected,
            "dof": self.dof,
            "cond": self.cond,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HarmonicFit:
        """The fit :meth:`to_dict` wrote (``model`` is a description, not read)."""
        mid = data.get("marker_id")
        return cls(
            offset_mm=float(data["offset_mm"]),
            offset_se_mm=float(data["offset_se_mm"]),
            harmonics=tuple(Harmonic.from_dict(h) for h in data["harmonics"]),
            rms_mm=float(data["rms_mm"]),
            n_samples=int(data["n_samples"]),
            dof=int(data["dof"]),
            cond=float(data["cond"]),
            marker_id=None if mid is None else int(mid),
            n_rejected=int(data.get("n_rejected", 0)),
        )


def max_harmonic(azimuths_per_rev: int) -> int:
    """floor((M - 1) / 2): the highest harmonic M azimuths a revolution resolve without aliasing."""
    return (azimuths_per_rev - 1) // 2


def _design(psi_deg: NDArray[np.float64], k_n: int) -> NDArray[np.float64]:
    rad = np.radians(psi_deg)
    cols = [np.ones_like(rad)]
    for k in range(1, k_n + 1):
        cols += [np.cos(k * rad), np.sin(k * rad)]
    return np.column_stack(cols)


def fit_harmonics(
    psi_deg: ArrayLike,
    flap_mm: ArrayLike,
    *,
    azimuths_per_rev: int,
    n_harmonics: int | None = None,
    reject_k_sigma: float | None = None,
    cond_max: float = 1e8,
    min_dof: int = 1,
) -> HarmonicFit:
    """Rotor harmonics k = 1..K fitted by linear least squares to (n,) samples at azimuths psi_deg.

    The samples may come from any number of revolutions, in any order, with gaps.
    n_harmonics: K (default :func:`max_harmonic`). reject_k_sigma: if given, samples whose
    residual from the fitted law exceeds that many robust sigmas (1.4826 MAD of the
    residuals) are dropped and the law refitted, until none is (at most 5 rounds). Use a
    generous k (4): gross outliers go, and the fit and its standard errors stay those of
    plain least squares (a 2-sigma cut would cost 26 % of the variance and bias the
    errors low, see :mod:`flapscope.rotor.stats`). Raises FitError ``aliased`` when
    K > floor((M - 1) / 2), ``too_few_points`` when there are fewer than 2K + 1 distinct
    azimuths or fewer than 2K + 1 + min_dof samples, ``ill_conditioned`` when the design
    matrix's condition number exceeds cond_max.
    """
    p_all = np.asarray(psi_deg, dtype=np.float64).ravel()
    h_all = np.asarray(flap_mm, dtype=np.float64).ravel()
    if p_all.shape != h_all.shape:
        raise ValueError(f"fit_harmonics: psi_deg {p_all.shape} and flap_mm {h_all.shape} differ in shape")
    if not (np.all(np.isfinite(p_all)) and np.all(np.isfinite(h_all))):
        raise ValueError("fit_harmonics: NaN or infinite input")
    kmax = max_harmonic(azimuths_per_rev)
    k_n = kmax if n_harmonics is None else int(n_harmonics)
    if k_n < 0 or k_n > kmax:
        raise FitError(
            "aliased",
            f"{k_n} harmonics asked; {azimuths_per_rev} azimuths a revolution resolve at most {kmax}",
        )
    n_par = 2 * k_n + 1
    keep = np.ones(p_all.size, dtype=np.bool_)
    for _ in range(6 if reject_k_sigma is not None else 1):
        p, h = p_all[keep], h_all[keep]
        distinct = np.unique(np.round(np.mod(p, 360.0), 9)).size
        if distinct < n_par or p.size < n_par + min_dof:
            raise FitError(
                "too_few_points",
                f"{p.size} samples at {distinct} distinct azimuths; {k_n} harmonics need {n_par} azimuths "
                f"and {n_par + min_dof} samples",
            )
        x = _design(p, k_n)
        q, r = np.linalg.qr(x)
        sv = np.linalg.svd(r, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else float("inf")
        if not cond <= cond_max:
            raise FitError(
                "ill_conditioned", f"design matrix condition number {cond:.3g} exceeds {cond_max:.3g}"
            )
        coef = np.linalg.solve(r, q.T @ h)
        if reject_k_sigma is None:
            break
        res_all = h_all - _design(p_all, k_n) @ coef
        scale = 1.4826 * float(np.median(np.abs(res_all[keep] - np.median(res_all[keep]))))
        new_keep = np.abs(res_all) <= reject_k_sigma * scale if scale > 0.0 else keep
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    resid = h - x @ coef
    dof = int(p.size - n_par)
    s2 = float(resid @ resid) / max(dof, 1)
    r_inv = np.linalg.inv(r)
    cov = s2 * (r_inv @ r_inv.T)
    harmonics = []
    for k in range(1, k_n + 1):
        i = 2 * k - 1
        a, b = float(coef[i]), float(coef[i + 1])
        amp, ph, amp_se, ph_se = amplitude_phase(a, b, cov[i : i + 2, i : i + 2])
        harmonics.append(
            Harmonic(
                k=k,
                a_cos_mm=a,
                b_sin_mm=b,
                amplitude_mm=amp,
                phase_deg=ph,
                a_cos_se_mm=float(np.sqrt(cov[i, i])),
                b_sin_se_mm=float(np.sqrt(cov[i + 1, i + 1])),
                amplitude_se_mm=amp_se,
                phase_se_deg=ph_se,
            )
        )
    return HarmonicFit(
        offset_mm=float(coef[0]),
        offset_se_mm=float(np.sqrt(cov[0, 0])),
        harmonics=tuple(harmonics),
        rms_mm=float(np.sqrt(np.mean(resid**2))),
        n_samples=int(p.size),
        dof=dof,
        cond=cond,
        n_rejected=int(p_all.size - p.size),
    )


def fit_marker_law(
    samples: FlapSamples,
    marker_id: int,
    *,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    n_harmonics: int | None = None,
    reject_k_sigma: float | None = 4.0,
    only_used: bool = False,
) -> HarmonicFit:
    """:func:`fit_harmonics` on one marker's raw samples of all revolutions.

    By default every sample is used, with gross outliers (beyond ``reject_k_sigma`` = 4
    robust sigmas of the fitted law) dropped. ``only_used`` restricts the fit to the
    samples the flap table's 2-sigma rejection kept, as the paper's averaged data; its
    standard errors are then about 30 % too small (the kept residuals are trimmed).
    """
    sel = samples.marker_id == marker_id
    if only_used:
        sel &= samples.used
    psi = azimuth0_deg + samples.azimuth_index[sel] * (360.0 / azimuths_per_rev)
    fit = fit_harmonics(
        psi,
        samples.flap_mm[sel],
        azimuths_per_rev=azimuths_per_rev,
        n_harmonics=n_harmonics,
        reject_k_sigma=reject_k_sigma,
    )
    return replace(fit, marker_id=int(marker_id))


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
