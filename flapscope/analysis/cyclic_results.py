"""A campaign's cyclic-pitch deltas, session by session: at r/R through the mode fits, and per marker.

:func:`cyclic_campaign` pairs each cyclic session with its 0-cyclic base
(:func:`~flapscope.analysis.cyclic.pair_cyclic_sessions`) and fits the 1/rev sine to its
deltas at r/R and to each marker's. :class:`CyclicResults` is cyclic.json; its tables
each have their own kind over the same data: :class:`CyclicResults` itself (cyclic.csv,
one row per cyclic session and azimuth), :class:`CyclicFits` (cyclic_fits.csv, one row
per cyclic session), :class:`CyclicMarkerFits` (cyclic_marker_fits.csv) and
:class:`CyclicMarkerDeltas` (cyclic_marker_deltas.csv).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import numpy as np

from flapscope.analysis.cyclic import (
    DeltaSeries,
    SessionDescriptor,
    SineFit,
    cyclic_delta_at,
    cyclic_delta_per_marker,
    fit_cyclic_sine,
    pair_cyclic_sessions,
)
from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapTable
from flapscope.uncertainty import Errors

DEFAULT_R_OVER_R = 0.7


@dataclass(frozen=True)
class MarkerCyclic:
    """One marker's deltas of a cyclic session and their sine fit (None when it cannot be fitted)."""

    marker_id: int
    fit: SineFit | None
    series: DeltaSeries

    def to_dict(self) -> dict[str, Any]:
        return {
            "marker_id": self.marker_id,
            "fit": None if self.fit is None else self.fit.to_dict(),
            "series": self.series.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MarkerCyclic:
        fit = data.get("fit")
        return cls(
            int(data["marker_id"]),
            None if fit is None else SineFit.from_dict(fit),
            DeltaSeries.from_dict(data["series"]),
        )


@dataclass(frozen=True)
class CyclicResult:
    """One cyclic session against its 0-cyclic base.

    paired: False for a cyclic session without a unique base (then base_label,
    cyclic_deg and r_over_R are None and failure says why). deltas: the deltas at
    r_over_R through each azimuth's mode fit, and fit their sine (both None, with the
    failure, when either cannot be made); per_marker: each marker's.
    """

    label: str
    base_label: str | None
    cyclic_deg: float | None
    r_over_R: float | None
    fit: SineFit | None
    deltas: DeltaSeries | None
    per_marker: tuple[MarkerCyclic, ...] = ()
    failure: str | None = None

    @property
    def paired(self) -> bool:
        return self.base_label is not None

    def to_dict(self) -> dict[str, Any]:
        """cyclic.json's entry: deltas one dict per azimuth with the fit's value there."""
        if not self.paired:
            return {
                "label": self.label,
                "base_label": None,
                "failure": self.failure,
                "deltas": [],
                "fit": None,
            }
        out: dict[str, Any] = {
            "label": self.label,
            "base_label": self.base_label,
            "cyclic_deg": self.cyclic_deg,
            "r_over_R": self.r_over_R,
            "fit": None if self.fit is None else self.fit.to_dict(),
            "deltas": self.delta_rows(),
            "delta_errors": None
            if self.deltas is None or self.deltas.errors is None or self.fit is None
            else self.deltas.errors.to_dict(),
        }
        if self.failure is not None:
            out["failure"] = self.failure
        out["per_marker"] = [m.to_dict() for m in self.per_marker]
        return out

    def delta_rows(self) -> list[dict[str, Any]]:
        """The deltas at r/R, one dict per azimuth: index, psi, delta, its se, the fit there, its U95."""
        d, fit = self.deltas, self.fit
        if d is None or fit is None:
            return []
        fitted = fit.evaluate(d.azimuth_deg)
        u95 = d.u95()
        return [
            {
                "azimuth_index": int(d.azimuth_index[i]),
                "azimuth_deg": float(d.azimuth_deg[i]),
                "delta_mm": float(d.delta_mm[i]),
                "delta_se_mm": float(d.delta_se_mm[i]),
                "fit_mm": float(fitted[i]),
                "delta_u95_mm": float(u95[i]) if np.isfinite(u95[i]) else None,
            }
            for i in range(d.azimuth_index.size)
        ]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CyclicResult:
        """The entry :meth:`to_dict` wrote."""
        failure = data.get("failure")
        if data.get("base_label") is None:
            return cls(
                str(data["label"]),
                None,
                None,
                None,
                None,
                None,
                (),
                None if failure is None else str(failure),
            )
        fit = data.get("fit")
        rows = data.get("deltas")
        x = float(data["r_over_R"])
        err = data.get("delta_errors")
        # No deltas key (summary.json leaves them out) or no fit: no deltas.
        deltas = (
            DeltaSeries(
                azimuth_index=np.array([r["azimuth_index"] for r in rows], dtype=np.int64),
                azimuth_deg=np.array([r["azimuth_deg"] for r in rows], dtype=np.float64),
                delta_mm=np.array([r["delta_mm"] for r in rows], dtype=np.float64),
                delta_se_mm=np.array([r["delta_se_mm"] for r in rows], dtype=np.float64),
                r_over_R=x,
                errors=None if err is None else Errors.from_dict(err),
            )
            if fit is not None and rows is not None
            else None
        )
        return cls(
            label=str(data["label"]),
            base_label=str(data["base_label"]),
            cyclic_deg=float(data["cyclic_deg"]),
            r_over_R=x,
            fit=None if fit is None else SineFit.from_dict(fit),
            deltas=deltas,
            per_marker=tuple(MarkerCyclic.from_dict(m) for m in data.get("per_marker", [])),
            failure=None if failure is None else str(failure),
        )


_LABEL = Column("label", "", "the cyclic session")
_BASE = Column("base_label", "", "its 0-cyclic session of the same rotor speed, collective and approach")
_CYCLIC = Column("cyclic_deg", "deg", "the cyclic session's cyclic pitch")
_X = Column("r_over_R", "1", "the radius the deltas are taken at, through each azimuth's mode fit")
_AZ = Column("azimuth_index", "", "the azimuth trigger's index i")
_PSI = Column("azimuth_deg", "deg", "psi = azimuth0_deg + i * 360 / azimuths_per_rev")
_FIT = (
    Column("amplitude_mm", "mm", "d0 of the fit delta = d0 sin(psi + d2) + d3"),
    Column("phase_deg", "deg", "d2, in (-180, 180]"),
    Column("offset_mm", "mm", "d3"),
    Column("rms_mm", "mm", "RMS residual of the fit"),
)
_FIT_SE = (
    Column("amplitude_se_mm", "mm", "d0's standard error"),
    Column("phase_se_deg", "deg", "d2's standard error (180 when d0 is 0)"),
    Column("offset_se_mm", "mm", "d3's standard error"),
    Column("n_points", "", "deltas fitted"),
    Column("dof", "", "residual degrees of freedom, n_points - 3"),
)
_FIT_U95 = (
    Column(
        "amplitude_u95_mm",
        "mm",
        "d0's expanded uncertainty at 95 %: both sessions' scatter over their revolutions (correlated across "
        "azimuths), and their reference's and calibration's, which they share and which cancel in the "
        "difference; empty when unknown",
    ),
    Column("phase_u95_deg", "deg", "d2's expanded uncertainty at 95 % (at most 180); empty when unknown"),
    Column("offset_u95_mm", "mm", "d3's expanded uncertainty at 95 %; empty when unknown"),
)
_FIT_FLOOR = (
    Column("noise_floor_mm", "mm", "the amplitude that noise alone would exceed with 5 % probability"),
    Column("significant", "", "true when d0 stands above the noise floor; empty when unknown"),
)
_DELTA_U95 = Column(
    "delta_u95_mm",
    "mm",
    "the delta's expanded uncertainty at 95 % (what the two sessions share cancels); empty when unknown",
)


def _fit_cells(fit: SineFit | None, *, se: bool) -> Row:
    names = [c.name for c in (*_FIT, *(_FIT_SE if se else ()))]
    if fit is None:
        return {n: None for n in names}
    return {n: getattr(fit, n) for n in names}


def _u95_cells(fit: SineFit | None, *, floor: bool) -> Row:
    names = [c.name for c in (*_FIT_U95, *(_FIT_FLOOR if floor else ()))]
    if fit is None:
        return {n: None for n in names}
    return {n: getattr(fit, n) for n in names}


@dataclass(frozen=True)
class _Cyclic(FixedColumns):
    """The campaign's cyclic sessions; every table kind of them has cyclic.json's JSON."""

    results: tuple[CyclicResult, ...]

    def to_dict(self) -> dict[str, Any]:
        """cyclic.json: ``{"cyclic": [entry per cyclic session]}``."""
        return {"cyclic": [r.to_dict() for r in self.results]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        return cls(tuple(CyclicResult.from_dict(d) for d in data["cyclic"]))


@dataclass(frozen=True)
class CyclicResults(_Cyclic):
    """Cyclic deltas (cyclic.json); cyclic.csv: one row per paired session and azimuth, the fit repeated."""

    KIND: ClassVar[str] = "cyclic"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _LABEL,
        _BASE,
        _CYCLIC,
        _X,
        _AZ,
        _PSI,
        Column("delta_mm", "mm", "the cyclic session's flap at r/R minus its base's, at this azimuth"),
        Column("fit_mm", "mm", "the fit's value at this azimuth"),
        *_FIT,
        Column("delta_se_mm", "mm", "delta_mm's standard error, from the mode fits' covariances"),
        _DELTA_U95,
        *_FIT_U95,
    )

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for r in self.results:
            cells = _fit_cells(r.fit, se=False)
            u95 = _u95_cells(r.fit, floor=False)
            for d in r.delta_rows():
                out.append(
                    {
                        "label": r.label,
                        "base_label": r.base_label,
                        "cyclic_deg": r.cyclic_deg,
                        "r_over_R": r.r_over_R,
                        "azimuth_index": d["azimuth_index"],
                        "azimuth_deg": d["azimuth_deg"],
                        "delta_mm": d["delta_mm"],
                        "fit_mm": d["fit_mm"],
                        **cells,
                        "delta_se_mm": d["delta_se_mm"],
                        "delta_u95_mm": d["delta_u95_mm"],
                        **u95,
                    }
                )
        return out

    def fits(self) -> CyclicFits:
        return CyclicFits(self.results)

    def marker_fits(self) -> CyclicMarkerFits:
        return CyclicMarkerFits(self.results)

    def marker_deltas(self) -> CyclicMarkerDeltas:
        return CyclicMarkerDeltas(self.results)


@dataclass(frozen=True)
class CyclicFits(_Cyclic):
    """cyclic_fits.csv: one row per cyclic session, its fit at r/R or why there is none."""

    KIND: ClassVar[str] = "cyclic_fits"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _LABEL,
        Column("base_label", "", "its 0-cyclic session; empty when it has none (failure says why)"),
        _CYCLIC,
        _X,
        *_FIT,
        *_FIT_SE,
        Column("failure", "", "why the session has no fit; empty when it has one"),
        *_FIT_U95,
        *_FIT_FLOOR,
    )

    def rows(self) -> list[Row]:
        return [
            {
                "label": r.label,
                "base_label": r.base_label,
                "cyclic_deg": r.cyclic_deg,
                "r_over_R": r.r_over_R,
                **_fit_cells(r.fit, se=True),
                "failure": r.failure,
                **_u95_cells(r.fit, floor=True),
            }
            for r in self.results
        ]


@dataclass(frozen=True)
class CyclicMarkerFits(_Cyclic):
    """cyclic_marker_fits.csv: one row per cyclic session and marker, its own deltas' sine fit."""

    KIND: ClassVar[str] = "cyclic_marker_fits"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _LABEL,
        _BASE,
        _CYCLIC,
        Column("marker_id", "", "the marker"),
        *_FIT,
        *_FIT_SE,
        *_FIT_U95,
        *_FIT_FLOOR,
    )

    def rows(self) -> list[Row]:
        return [
            {
                "label": r.label,
                "base_label": r.base_label,
                "cyclic_deg": r.cyclic_deg,
                "marker_id": m.marker_id,
                **_fit_cells(m.fit, se=True),
                **_u95_cells(m.fit, floor=True),
            }
            for r in self.results
            for m in r.per_marker
        ]


@dataclass(frozen=True)
class CyclicMarkerDeltas(_Cyclic):
    """cyclic_marker_deltas.csv: one row per cyclic session, marker and azimuth."""

    KIND: ClassVar[str] = "cyclic_marker_deltas"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _LABEL,
        _BASE,
        Column("marker_id", "", "the marker"),
        _AZ,
        _PSI,
        Column(
            "delta_mm", "mm", "the marker's flap in the cyclic session minus in its base, at this azimuth"
        ),
        Column("delta_se_mm", "mm", "delta_mm's standard error, from the two rows' flap_se_mm"),
        Column("fit_mm", "mm", "the marker's fit at this azimuth; empty when it has none"),
        _DELTA_U95,
    )

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for r in self.results:
            for m in r.per_marker:
                s = m.series
                fitted = None if m.fit is None else m.fit.evaluate(s.azimuth_deg)
                u95 = s.u95()
                for i in range(s.azimuth_index.size):
                    out.append(
                        {
                            "label": r.label,
                            "base_label": r.base_label,
                            "marker_id": m.marker_id,
                            "azimuth_index": int(s.azimuth_index[i]),
                            "azimuth_deg": float(s.azimuth_deg[i]),
                            "delta_mm": float(s.delta_mm[i]),
                            "delta_se_mm": float(s.delta_se_mm[i]),
                            "fit_mm": None if fitted is None else float(fitted[i]),
                            "delta_u95_mm": float(u95[i]) if np.isfinite(u95[i]) else None,
                        }
                    )
        return out


def cyclic_campaign(
    tables: Mapping[str, FlapTable],
    sessions: Sequence[SessionDescriptor],
    *,
    hinge_offset_mm: float,
    r_over_R: float = DEFAULT_R_OVER_R,
) -> CyclicResults:
    """Per cyclic session of ``sessions``: its 0-cyclic base, the deltas at ``r_over_R`` and the 1/rev fit.

    tables: each session's flap table by label. Deltas per azimuth at r/R (through each
    session's mode fits, as the paper at 0.7 R) with their sine fit d0 sin(psi + d2) + d3,
    and the same fit per marker. Paired sessions come first, in the order of
    ``sessions``; then those without a unique base, with the reason.
    """
    pairing = pair_cyclic_sessions(sessions)
    out: list[CyclicResult] = []
    for pair in pairing.pairs:
        cyc = tables[pair.label]
        base = tables[pair.base_label]
        fit: SineFit | None = None
        deltas: DeltaSeries | None = None
        failure: str | None = None
        try:
            series = cyclic_delta_at(cyc, base, hinge_offset_mm=hinge_offset_mm, r_over_R=r_over_R)
            fit = fit_cyclic_sine(series.azimuth_deg, series.delta_mm, errors=series.errors)
            deltas = series
        except FitError as exc:
            failure = str(exc)
        per_marker: list[MarkerCyclic] = []
        try:
            marker_series = sorted(cyclic_delta_per_marker(cyc, base).items())
        except FitError:
            marker_series = []
        for mid, ds in marker_series:
            try:
                mfit: SineFit | None = fit_cyclic_sine(ds.azimuth_deg, ds.delta_mm, errors=ds.errors)
            except FitError:
                mfit = None
            per_marker.append(MarkerCyclic(int(mid), mfit, ds))
        out.append(
            CyclicResult(
                label=pair.label,
                base_label=pair.base_label,
                cyclic_deg=pair.cyclic_deg,
                r_over_R=r_over_R,
                fit=fit,
                deltas=deltas,
                per_marker=tuple(per_marker),
                failure=failure,
            )
        )
    for label, reason in pairing.unpaired:
        out.append(CyclicResult(label, None, None, None, None, None, (), reason))
    return CyclicResults(tuple(out))
