"""A session's time laws, marker by marker: the harmonic fit, the series, its spectrum, the paper's fit.

:func:`time_laws` fits every marker of the blade (METHOD.md step 8;
:mod:`flapscope.analysis.harmonics` and :mod:`flapscope.analysis.paper_law`); a marker
whose fit cannot be made keeps the reason instead. :class:`TimeLaws` is laws.json, and
its four tables each have their own kind over the same data (so that one stored
laws.json gives all four CSVs): :class:`TimeLaws` itself (laws.csv, one row per marker
and harmonic), :class:`LawSpectra` (spectrum.csv), :class:`PaperFits` (paper_fit.csv)
and :class:`LawSeries` (series.csv).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Self

from flapscope.analysis.harmonics import (
    HarmonicFit,
    Series,
    Spectrum,
    amplitude_spectrum,
    fit_marker_law,
    marker_series,
)
from flapscope.analysis.paper_law import FreeSineFit, fit_free_sines, moving_average_3
from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapResult

_MARKER = Column("marker_id", "", "the marker's id")
_R_MM = Column("r_mm", "mm", "the marker's mean distance from the shaft axis over the session")
_R_OVER_R = Column("r_over_R", "1", "r_mm over the tip radius R")


@dataclass(frozen=True)
class MarkerLaw:
    """One marker's time law; a part that could not be fitted is None, with the reason.

    harmonic_fit (or harmonic_failure); series: the marker's samples of whole
    revolutions; spectrum: the series' amplitude spectrum; paper_fit: the paper's
    free-sine fit to the 3-point average of the series (or paper_failure, which also says
    why a series or spectrum is missing).
    """

    marker_id: int
    r_mm: float
    r_over_R: float
    harmonic_fit: HarmonicFit | None
    series: Series | None
    spectrum: Spectrum | None
    paper_fit: FreeSineFit | None
    harmonic_failure: str | None = None
    paper_failure: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """laws.json's entry: the failures' keys only where a part failed."""
        out: dict[str, Any] = {
            "marker_id": self.marker_id,
            "r_mm": self.r_mm,
            "r_over_R": self.r_over_R,
            "harmonic_fit": None if self.harmonic_fit is None else self.harmonic_fit.to_dict(),
        }
        if self.harmonic_failure is not None:
            out["harmonic_failure"] = self.harmonic_failure
        out["series"] = None if self.series is None else self.series.to_dict()
        out["spectrum"] = None if self.spectrum is None else self.spectrum.to_dict()
        out["paper_fit"] = None if self.paper_fit is None else self.paper_fit.to_dict()
        if self.paper_failure is not None:
            out["paper_failure"] = self.paper_failure
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MarkerLaw:
        """The entry :meth:`to_dict` wrote."""
        hf, se, sp, pf = (data.get(k) for k in ("harmonic_fit", "series", "spectrum", "paper_fit"))
        return cls(
            marker_id=int(data["marker_id"]),
            r_mm=float(data["r_mm"]),
            r_over_R=float(data["r_over_R"]),
            harmonic_fit=None if hf is None else HarmonicFit.from_dict(hf),
            series=None if se is None else Series.from_dict(se),
            spectrum=None if sp is None else Spectrum.from_dict(sp),
            paper_fit=None if pf is None else FreeSineFit.from_dict(pf),
            harmonic_failure=None if data.get("harmonic_failure") is None else str(data["harmonic_failure"]),
            paper_failure=None if data.get("paper_failure") is None else str(data["paper_failure"]),
        )


@dataclass(frozen=True)
class _Laws(FixedColumns):
    """The markers' laws; every table kind of them has the same JSON, laws.json's."""

    laws: tuple[MarkerLaw, ...]

    def to_dict(self) -> dict[str, Any]:
        """laws.json: ``{"laws": [entry per marker]}``."""
        return {"laws": [law.to_dict() for law in self.laws]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        """The laws :meth:`to_dict` wrote."""
        return cls(tuple(MarkerLaw.from_dict(d) for d in data["laws"]))


@dataclass(frozen=True)
class TimeLaws(_Laws):
    """A session's time laws (laws.json); its table laws.csv: one row per marker and harmonic.

    A marker without a harmonic fit has no row (laws.json says why).
    """

    KIND: ClassVar[str] = "laws"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _MARKER,
        _R_MM,
        _R_OVER_R,
        Column("k", "", "the harmonic: k per revolution, 1 .. floor((azimuths_per_rev - 1) / 2)"),
        Column("amplitude_mm", "mm", "A_k of h = a0 + sum_k A_k sin(k psi + phi_k)"),
        Column("amplitude_se_mm", "mm", "A_k's standard error"),
        Column("phase_deg", "deg", "phi_k, in (-180, 180]"),
        Column("phase_se_deg", "deg", "phi_k's standard error (180 when A_k is 0)"),
        Column("a_cos_mm", "mm", "a_k of the same harmonic as a_k cos k psi + b_k sin k psi"),
        Column("a_cos_se_mm", "mm", "a_k's standard error"),
        Column("b_sin_mm", "mm", "b_k"),
        Column("b_sin_se_mm", "mm", "b_k's standard error"),
        Column("offset_mm", "mm", "a0, the law's mean (the same on every row of the marker)"),
        Column("offset_se_mm", "mm", "a0's standard error"),
        Column("rms_mm", "mm", "RMS residual of the samples from the law"),
        Column("n_samples", "", "samples fitted (all revolutions)"),
        Column("n_rejected", "", "samples dropped as gross outliers (beyond 4 robust sigmas)"),
        Column("dof", "", "residual degrees of freedom"),
        Column("cond", "1", "condition number of the design matrix"),
        Column(
            "amplitude_u95_mm",
            "mm",
            "A_k's expanded uncertainty at 95 %: the scatter over revolutions (cluster-robust: what one "
            "revolution's samples share counts once), the reference's and the calibration's; empty when unknown",
        ),
        Column(
            "phase_u95_deg", "deg", "phi_k's expanded uncertainty at 95 % (at most 180); empty when unknown"
        ),
        Column("a_cos_u95_mm", "mm", "a_k's expanded uncertainty at 95 %"),
        Column("b_sin_u95_mm", "mm", "b_k's expanded uncertainty at 95 %"),
        Column("offset_u95_mm", "mm", "a0's expanded uncertainty at 95 %"),
        Column(
            "noise_floor_mm",
            "mm",
            "the amplitude noise alone would exceed with 5 % probability, from (a_k, b_k)'s uncertainty",
        ),
        Column("significant", "", "true when A_k stands above the noise floor; false: within the noise"),
        Column(
            "order",
            "",
            "the law's order chosen from the data: its highest harmonic above the noise floor (the same on "
            "every row of the marker; every k is still listed)",
        ),
        Column("u_dof", "", "effective degrees of freedom of (a_k, b_k)'s uncertainty"),
        Column("dominant", "", "the largest part of A_k's uncertainty: scatter, reference or calibration"),
    )

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for law in self.laws:
            fit = law.harmonic_fit
            if fit is None:
                continue
            for h in fit.harmonics:
                out.append(
                    {
                        "marker_id": law.marker_id,
                        "r_mm": law.r_mm,
                        "r_over_R": law.r_over_R,
                        "k": h.k,
                        "amplitude_mm": h.amplitude_mm,
                        "amplitude_se_mm": h.amplitude_se_mm,
                        "phase_deg": h.phase_deg,
                        "phase_se_deg": h.phase_se_deg,
                        "a_cos_mm": h.a_cos_mm,
                        "a_cos_se_mm": h.a_cos_se_mm,
                        "b_sin_mm": h.b_sin_mm,
                        "b_sin_se_mm": h.b_sin_se_mm,
                        "offset_mm": fit.offset_mm,
                        "offset_se_mm": fit.offset_se_mm,
                        "rms_mm": fit.rms_mm,
                        "n_samples": fit.n_samples,
                        "n_rejected": fit.n_rejected,
                        "dof": fit.dof,
                        "cond": fit.cond,
                        "amplitude_u95_mm": h.amplitude_u95_mm,
                        "phase_u95_deg": h.phase_u95_deg,
                        "a_cos_u95_mm": h.a_cos_u95_mm,
                        "b_sin_u95_mm": h.b_sin_u95_mm,
                        "offset_u95_mm": fit.offset_u95_mm,
                        "noise_floor_mm": h.noise_floor_mm,
                        "significant": h.significant,
                        "order": fit.order,
                        "u_dof": h.dof,
                        "dominant": h.dominant,
                    }
                )
        return out

    def spectra(self) -> LawSpectra:
        return LawSpectra(self.laws)

    def paper_fits(self) -> PaperFits:
        return PaperFits(self.laws)

    def series(self) -> LawSeries:
        return LawSeries(self.laws)


@dataclass(frozen=True)
class LawSpectra(_Laws):
    """The markers' amplitude spectra (the paper's Fig. 13): spectrum.csv, one row per marker and bin."""

    KIND: ClassVar[str] = "spectrum"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _MARKER,
        _R_OVER_R,
        Column("bin", "", "the FFT bin j, 0 .. N/2"),
        Column("per_rev", "1", "the bin's frequency in harmonics of the rotor frequency, j M / N"),
        Column("omega_over_pi", "1", "the normalised digital angular frequency over pi, 2 j / N"),
        Column(
            "amplitude_mm",
            "mm",
            "one-sided amplitude of the mean-removed series (a sinusoid of amplitude A shows as A)",
        ),
        Column("n_samples", "", "N, the series' length (whole revolutions times azimuths_per_rev M)"),
    )

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for law in self.laws:
            sp = law.spectrum
            if sp is None:
                continue
            for j in range(sp.amplitude_mm.size):
                out.append(
                    {
                        "marker_id": law.marker_id,
                        "r_over_R": law.r_over_R,
                        "bin": j,
                        "per_rev": float(sp.per_rev[j]),
                        "omega_over_pi": float(sp.omega_over_pi[j]),
                        "amplitude_mm": float(sp.amplitude_mm[j]),
                        "n_samples": sp.n_samples,
                    }
                )
        return out


@dataclass(frozen=True)
class PaperFits(_Laws):
    """The paper's free-sine fits: paper_fit.csv, one row per marker and sine term (largest first)."""

    KIND: ClassVar[str] = "paper_fit"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _MARKER,
        _R_OVER_R,
        Column("term", "", "the term's rank by amplitude, 1 = largest"),
        Column("amplitude_mm", "mm", "b of b sin(w n + phi), fitted to the 3-point average of the series"),
        Column("per_rev", "1", "the term's frequency in harmonics of the rotor frequency, w M / (2 pi)"),
        Column("omega_rad_per_sample", "rad", "w, per sample n (n = 0 at the series' first sample)"),
        Column("phase_deg", "deg", "phi, in (-180, 180]"),
        Column("mean_mm", "mm", "the mean removed before fitting"),
        Column("rms_mm", "mm", "RMS residual of the fit"),
        Column("n_samples", "", "samples of the series"),
        Column("nfev", "", "function evaluations of the solver"),
    )

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for law in self.laws:
            pf = law.paper_fit
            if pf is None:
                continue
            for i, t in enumerate(pf.terms, start=1):
                out.append(
                    {
                        "marker_id": law.marker_id,
                        "r_over_R": law.r_over_R,
                        "term": i,
                        "amplitude_mm": t.amplitude_mm,
                        "per_rev": t.per_rev,
                        "omega_rad_per_sample": t.omega_rad_per_sample,
                        "phase_deg": t.phase_deg,
                        "mean_mm": pf.mean_mm,
                        "rms_mm": pf.rms_mm,
                        "n_samples": pf.n_samples,
                        "nfev": pf.nfev,
                    }
                )
        return out


@dataclass(frozen=True)
class LawSeries(_Laws):
    """The series the spectra and the paper's fits are made from: series.csv, one row per marker and sample."""

    KIND: ClassVar[str] = "series"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _MARKER,
        _R_OVER_R,
        Column("n", "", "the sample's number in the series, 0 .. N - 1"),
        Column("revolution", "", "the sample's revolution (incomplete revolutions are left out)"),
        Column("azimuth_index", "", "the sample's azimuth index, n mod azimuths_per_rev"),
        Column("psi_deg", "deg", "rotor azimuth of the sample, growing by 360 each revolution"),
        Column("flap_mm", "mm", "the sample's flap (rejected samples included, as the paper's raw series)"),
    )

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for law in self.laws:
            se = law.series
            if se is None:
                continue
            m = se.azimuths_per_rev
            psi = se.psi_deg
            for n in range(se.flap_mm.size):
                out.append(
                    {
                        "marker_id": law.marker_id,
                        "r_over_R": law.r_over_R,
                        "n": n,
                        "revolution": int(se.revolutions[n // m]),
                        "azimuth_index": n % m,
                        "psi_deg": float(psi[n]),
                        "flap_mm": float(se.flap_mm[n]),
                    }
                )
        return out


def time_laws(
    flap: FlapResult,
    marker_ids: Sequence[int],
    *,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    paper_fit: bool = True,
) -> TimeLaws:
    """The time law of each of ``marker_ids`` that the flap table has, in that order.

    ``paper_fit=False`` skips the paper's free-sine fit (a nonlinear fit per marker, there
    to reproduce its figures): its part is then None, with the reason.
    """
    out: list[MarkerLaw] = []
    m = azimuths_per_rev
    table = flap.table
    for mid in marker_ids:
        sel = table.marker_id == mid
        if not sel.any():
            continue
        fit: HarmonicFit | None = None
        fit_failure: str | None = None
        series: Series | None = None
        spectrum: Spectrum | None = None
        paper: FreeSineFit | None = None
        paper_failure: str | None = None
        try:
            fit = fit_marker_law(
                flap.samples, mid, azimuths_per_rev=m, azimuth0_deg=azimuth0_deg, table=table
            )
        except FitError as exc:
            fit_failure = str(exc)
        try:
            series = marker_series(flap.samples, mid, azimuths_per_rev=m, azimuth0_deg=azimuth0_deg)
            spectrum = amplitude_spectrum(series.flap_mm, azimuths_per_rev=m)
            if paper_fit:
                paper = fit_free_sines(moving_average_3(series.flap_mm), azimuths_per_rev=m)
            else:
                paper_failure = "not asked for (paper_fit=False)"
        except FitError as exc:
            paper_failure = str(exc)
        out.append(
            MarkerLaw(
                marker_id=int(mid),
                r_mm=float(table.r_mm[sel].mean()),
                r_over_R=float(table.r_over_R[sel].mean()),
                harmonic_fit=fit,
                series=series,
                spectrum=spectrum,
                paper_fit=paper,
                harmonic_failure=fit_failure,
                paper_failure=paper_failure,
            )
        )
    return TimeLaws(tuple(out))
