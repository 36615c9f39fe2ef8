"""Fits of elastic twist: harmonics against azimuth per station, the first torsion mode along the span.

**Against azimuth** (per station): twist(psi) = t0 + sum_k A_k sin(k psi + phi_k), k = 1 ..
floor((M - 1) / 2), by linear least squares on the raw samples of every revolution
(:func:`flapscope.analysis.harmonics.fit_harmonics`, gross outliers past 4 robust sigmas
dropped), each term with its standard error and U95 (Student t on the fit's degrees of
freedom). The measured pitch against the reference is twist plus the commanded pitch, so its
1/rev is the twist's 1/rev plus the commanded cyclic's: compared with the command for cyclic
sessions.

**Along the span** (per azimuth): twist(r) = t_root + t_tip phi(x), x = (r - e) / (R - e),
phi(x) = sin(pi x / 2), e the hinge offset (taken as the pitch bearing) and R the tip radius,
weighted by each station's standard uncertainty. Why this model: a blade is a torsion beam
held at its root by the pitch link and free at its tip; its first torsion mode is
sin(pi x / 2), and its static twist under a torque spread along the span (aerodynamic
pitching moment, the propeller moment) is close to it (x (2 - x) for a uniform torque, within
0.056 of it everywhere), with no twist rate at the free tip, which a straight line (the
response to a torque at the tip alone) cannot have. With two to a handful of stations only a
one-shape fit is determined; t_root takes what reaches the whole blade alike (control-system
flexibility, actuator backlash: the commanded collective is not the blade's), t_tip the
elastic twist at the tip. Two stations determine it exactly (no residual); three or more
give a residual RMS that says how well the shape fits.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from flapscope.analysis.harmonics import HarmonicFit, fit_harmonics, max_harmonic
from flapscope.rotor.errors import FitError

F64 = NDArray[np.float64]

MODE_SHAPE = "sin(pi x / 2), x = (r - hinge_offset) / (tip_radius - hinge_offset)"


def coverage_factor(dof: float) -> float:
    """Student's t at 97.5 % for ``dof`` degrees of freedom (1.96 for infinitely many); NaN below 1."""
    if not dof >= 1.0:
        return math.nan
    if math.isinf(dof):
        return float(stats.norm.ppf(0.975))
    return float(stats.t.ppf(0.975, dof))


def combine(parts: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """(u, dof) of independent (u_i, dof_i) standard uncertainties: root sum of squares, and
    Welch-Satterthwaite's effective degrees of freedom (NaN where a part is unknown)."""
    if any(not math.isfinite(u) for u, _ in parts):
        return math.nan, math.nan
    u = math.sqrt(sum(ui * ui for ui, _ in parts))
    denominator = sum(ui**4 / d for ui, d in parts if ui > 0.0)
    if any(ui > 0.0 and not d >= 1.0 for ui, d in parts):
        return u, math.nan
    return u, (math.inf if denominator == 0.0 else u**4 / denominator)


def u95(u: float, dof: float) -> float:
    """The expanded uncertainty (95 %) of a standard uncertainty with ``dof`` degrees of freedom."""
    return u * coverage_factor(dof) if math.isfinite(u) else math.nan


def mode_shape(r_mm: F64, *, hinge_offset_mm: float, tip_radius_mm: float) -> F64:
    """phi(x) = sin(pi x / 2) of the module docstring at radii ``r_mm`` (any shape)."""
    x = (np.asarray(r_mm, dtype=np.float64) - hinge_offset_mm) / (tip_radius_mm - hinge_offset_mm)
    return np.asarray(np.sin(0.5 * np.pi * x), dtype=np.float64)


@dataclass(frozen=True)
class StationLaw:
    """One station's twist against azimuth: the harmonic fit (degrees), or why it has none.

    ``fit`` is a :class:`HarmonicFit` whose values are degrees (its ``_mm`` names are the
    flap laws'); :meth:`to_dict` names them ``_deg``. ``commanded_1rev_deg`` (a_cos, b_sin):
    the 1/rev the commanded pitch adds against the reference's, so that the measured pitch's
    1/rev is the twist's plus it.
    """

    station: int
    fit: HarmonicFit | None
    failure: str | None
    commanded_1rev_deg: tuple[float, float]

    def evaluate(self, psi_deg: F64) -> F64:
        """The law (deg) at azimuths ``psi_deg``; NaN without a fit."""
        if self.fit is None:
            return np.full(np.shape(psi_deg), np.nan)
        return self.fit.evaluate(psi_deg)

    def pitch_1rev(self) -> dict[str, float | None] | None:
        """The measured pitch's 1/rev (against the reference): a cos psi + b sin psi =
        A sin(psi + phi), with standard errors and U95; None without a 1/rev fitted."""
        if self.fit is None or not self.fit.harmonics:
            return None
        h = self.fit.harmonic(1)
        a = h.a_cos_mm + self.commanded_1rev_deg[0]
        b = h.b_sin_mm + self.commanded_1rev_deg[1]
        return _one_rev(a, b, h.a_cos_se_mm, h.b_sin_se_mm, self.fit.dof)

    def to_dict(self) -> dict[str, Any]:
        ca, cb = self.commanded_1rev_deg
        out: dict[str, Any] = {
            "station": self.station,
            "failure": self.failure,
            "commanded_1rev": _one_rev(ca, cb, 0.0, 0.0, math.inf),
            "pitch_1rev": self.pitch_1rev(),
            "fit": None,
        }
        if self.fit is not None:
            f = self.fit
            k95 = coverage_factor(f.dof)
            out["fit"] = {
                "model": "twist = t0 + sum_k A_k sin(k psi + phi_k), psi rotor azimuth (deg)",
                "offset_deg": f.offset_mm,
                "offset_se_deg": f.offset_se_mm,
                "harmonics": [
                    {
                        "k": h.k,
                        "a_cos_deg": h.a_cos_mm,
                        "b_sin_deg": h.b_sin_mm,
                        "amplitude_deg": h.amplitude_mm,
                        "phase_deg": h.phase_deg,
                        "a_cos_se_deg": h.a_cos_se_mm,
                        "b_sin_se_deg": h.b_sin_se_mm,
                        "amplitude_se_deg": h.amplitude_se_mm,
                        "phase_se_deg": h.phase_se_deg,
                        "amplitude_u95_deg": _nan_none(k95 * h.amplitude_se_mm),
                    }
                    for h in f.harmonics
                ],
                "rms_deg": f.rms_mm,
                "n_samples": f.n_samples,
                "n_rejected": f.n_rejected,
                "dof": f.dof,
                "cond": f.cond,
            }
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StationLaw:
        c = data["commanded_1rev"]
        fit = None
        f = data.get("fit")
        if f is not None:
            fit = HarmonicFit.from_dict(
                {
                    "offset_mm": f["offset_deg"],
                    "offset_se_mm": f["offset_se_deg"],
                    "harmonics": [
                        {
                            "k": h["k"],
                            "a_cos_mm": h["a_cos_deg"],
                            "b_sin_mm": h["b_sin_deg"],
                            "amplitude_mm": h["amplitude_deg"],
                            "phase_deg": h["phase_deg"],
                            "a_cos_se_mm": h["a_cos_se_deg"],
                            "b_sin_se_mm": h["b_sin_se_deg"],
                            "amplitude_se_mm": h["amplitude_se_deg"],
                            "phase_se_deg": h["phase_se_deg"],
                        }
                        for h in f["harmonics"]
                    ],
                    "rms_mm": f["rms_deg"],
                    "n_samples": f["n_samples"],
                    "n_rejected": f["n_rejected"],
                    "dof": f["dof"],
                    "cond": f["cond"],
                }
            )
        return cls(
            int(data["station"]), fit, data.get("failure"), (float(c["a_cos_deg"]), float(c["b_sin_deg"]))
        )


def _nan_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _one_rev(a: float, b: float, sa: float, sb: float, dof: float) -> dict[str, float | None]:
    """a cos psi + b sin psi = A sin(psi + phi): A, phi and their standard errors (first order)."""
    amp = math.hypot(a, b)
    phase = math.degrees(math.atan2(a, b))
    amp_se = math.sqrt((a * sa) ** 2 + (b * sb) ** 2) / amp if amp > 0.0 else math.hypot(sa, sb)
    phase_se = (
        min(math.degrees(math.sqrt((b * sa) ** 2 + (a * sb) ** 2) / amp**2), 180.0) if amp > 0.0 else 180.0
    )
    return {
        "a_cos_deg": a,
        "b_sin_deg": b,
        "amplitude_deg": amp,
        "phase_deg": phase,
        "amplitude_se_deg": amp_se,
        "phase_se_deg": phase_se,
        "amplitude_u95_deg": _nan_none(u95(amp_se, dof)) if amp_se > 0.0 else 0.0,
    }


def station_law(
    station: int,
    psi_deg: F64,
    twist_deg: F64,
    *,
    azimuths_per_rev: int,
    commanded_1rev_deg: tuple[float, float],
) -> StationLaw:
    """The harmonic law of one station's twist samples (see the module docstring)."""
    try:
        fit = fit_harmonics(
            psi_deg, twist_deg, azimuths_per_rev=azimuths_per_rev, n_harmonics=max_harmonic(azimuths_per_rev),
            reject_k_sigma=4.0,
        )  # fmt: skip
    except FitError as exc:
        return StationLaw(station, None, str(exc), commanded_1rev_deg)
    return StationLaw(station, fit, None, commanded_1rev_deg)


@dataclass(frozen=True)
class SpanFit:
    """The first torsion mode at one azimuth: twist(r) = root_deg + tip_deg phi(x), or why not.

    *_se_deg: standard errors (from the stations' standard uncertainties when weighted, else
    from the residuals); *_u95_deg: expanded; rms_deg: residual RMS over the stations; dof:
    stations - 2.
    """

    azimuth_index: int
    azimuth_deg: float
    n_stations: int
    root_deg: float | None = None
    tip_deg: float | None = None
    root_se_deg: float | None = None
    tip_se_deg: float | None = None
    root_u95_deg: float | None = None
    tip_u95_deg: float | None = None
    rms_deg: float | None = None
    dof: int = 0
    weighted: bool = False
    failure: str | None = None

    def evaluate(self, r_mm: F64, *, hinge_offset_mm: float, tip_radius_mm: float) -> F64:
        """The fitted twist (deg) at radii ``r_mm``; NaN without a fit."""
        if self.root_deg is None or self.tip_deg is None:
            return np.full(np.shape(r_mm), np.nan)
        phi = mode_shape(r_mm, hinge_offset_mm=hinge_offset_mm, tip_radius_mm=tip_radius_mm)
        return np.asarray(self.root_deg + self.tip_deg * phi, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SpanFit:
        return cls(**{k: data[k] for k in cls.__dataclass_fields__})


def span_fit(
    azimuth_index: int,
    azimuth_deg: float,
    r_mm: F64,
    twist_deg: F64,
    u_deg: F64,
    dof: F64,
    *,
    hinge_offset_mm: float,
    tip_radius_mm: float,
) -> SpanFit:
    """The mode fit of one azimuth's stations: radii, mean twists, their standard uncertainties and
    degrees of freedom, (S,) each (see the module docstring)."""
    ok = np.isfinite(twist_deg)
    r, t, u, nu = r_mm[ok], twist_deg[ok], u_deg[ok], dof[ok]
    n = int(t.size)
    if n < 2:
        return SpanFit(azimuth_index, azimuth_deg, n,
                       failure=f"too_few_stations: {n} station(s) at this azimuth; the mode fit needs 2")  # fmt: skip
    phi = mode_shape(r, hinge_offset_mm=hinge_offset_mm, tip_radius_mm=tip_radius_mm)
    x = np.column_stack([np.ones(n), phi])
    weighted = bool(np.all(np.isfinite(u)) and np.all(u > 0.0))
    w = 1.0 / u**2 if weighted else np.ones(n)
    xtwx = x.T @ (w[:, None] * x)
    if np.linalg.cond(xtwx) > 1e10:
        return SpanFit(azimuth_index, azimuth_deg, n,
                       failure="ill_conditioned: the stations are too close along the span for the mode fit")  # fmt: skip
    coef = np.linalg.solve(xtwx, x.T @ (w * t))
    resid = t - x @ coef
    dof_fit = n - 2
    if weighted:
        cov = np.linalg.inv(xtwx)
        nu_eff = float(np.min(nu)) if np.all(np.isfinite(nu)) else math.nan
    elif dof_fit > 0:
        cov = np.linalg.inv(xtwx) * float(resid @ resid) / dof_fit
        nu_eff = float(dof_fit)
    else:
        cov = np.full((2, 2), np.nan)
        nu_eff = math.nan
    se = np.sqrt(np.maximum(np.diag(cov), 0.0)) if np.all(np.isfinite(cov)) else np.array([np.nan, np.nan])
    k95 = coverage_factor(nu_eff)
    return SpanFit(
        azimuth_index=azimuth_index,
        azimuth_deg=azimuth_deg,
        n_stations=n,
        root_deg=float(coef[0]),
        tip_deg=float(coef[1]),
        root_se_deg=_nan_none(float(se[0])),
        tip_se_deg=_nan_none(float(se[1])),
        root_u95_deg=_nan_none(float(k95 * se[0])),
        tip_u95_deg=_nan_none(float(k95 * se[1])),
        rms_deg=float(np.sqrt(np.mean(resid**2))),
        dof=dof_fit,
        weighted=weighted,
    )
