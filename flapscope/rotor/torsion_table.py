"""Elastic twist per torsion station and azimuth (torsion.csv), with its laws and span fits.

From the sections of :mod:`flapscope.rotor.torsion`, a measurement session's and the
reference session's, per station, azimuth index and revolution:

- twist = theta - theta_ref - (commanded - commanded_ref): the section's pitch minus the
  reference session's pitch of the same station (the blade's built-in twist and the markers'
  surface drop out), minus the commanded pitch, collective + cyclic cos psi (session.json's
  ``collective_deg`` and ``cyclic_deg``, the cyclic taken as the 1/rev pitch whose peak is
  at psi = 0), against the reference's command (0 for the paper's flat reference run).
  theta_ref is the reference's law against azimuth to 1/rev, fitted to all its samples of
  the station: the slow flat blade's section pitch is the same at every azimuth, but a
  tilt of the hub frame's axis puts the same 1/rev into every session's pitch, which this
  cancels, while the fit averages the reference's noise and the centres' sub-pixel errors
  (a few thousandths of a pixel, the same at one place on the disk revolution after
  revolution) over all azimuths instead of keeping each azimuth's (``reference_model``
  "azimuth" keeps them: the mean at that azimuth alone, as flap does);
- flap at the pitch axis: the pitch-axis point's hub Z minus the reference's mean there;
- in-plane offset: the pitch-axis point's displacement from the reference's mean, along the
  direction of rotation (positive: the section leads).

Per station and azimuth, over the revolutions: the samples more than 2 sigma from the mean
twist are dropped (the paper's single pass, as flap), the rest averaged; each mean has a
standard uncertainty of type A (the mean's standard error, the reference's added in
quadrature) and U95 = t u with Student's t on the Welch-Satterthwaite degrees of freedom:
unknown (empty) with a single revolution on either side. Harmonics per station and the
first torsion mode per azimuth: :mod:`flapscope.rotor.torsion_fits`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor._util import int_list
from flapscope.rotor.errors import FitError
from flapscope.rotor.stats import sigma_clip
from flapscope.rotor.torsion import SectionSamples
from flapscope.rotor.torsion_fits import MODE_SHAPE, SpanFit, StationLaw, combine, span_fit, station_law, u95
from flapscope.rotor.torsion_layout import TorsionStation
from flapscope.rotor.torsion_reference import reference_laws, reference_means

F64 = NDArray[np.float64]
#: Degrees of freedom are stored up to this (an infinite number is JSON's no number).
MAX_DOF = 1e6


@dataclass(frozen=True)
class CommandedPitch:
    """A session's commanded pitch: collective + cyclic cos psi (deg)."""

    collective_deg: float
    cyclic_deg: float

    def at(self, psi_deg: F64) -> F64:
        return np.asarray(
            self.collective_deg + self.cyclic_deg * np.cos(np.radians(np.asarray(psi_deg, dtype=np.float64))),
            dtype=np.float64,
        )

    def to_dict(self) -> dict[str, Any]:
        return {"collective_deg": self.collective_deg, "cyclic_deg": self.cyclic_deg}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CommandedPitch:
        return cls(float(data["collective_deg"]), float(data["cyclic_deg"]))


def _floats(values: Any) -> list[float | None]:
    """JSON-safe: NaN (unknown) as None."""
    return [
        float(v) if math.isfinite(float(v)) else None for v in np.asarray(values, dtype=np.float64).ravel()
    ]


def _array(values: Sequence[float | None]) -> F64:
    return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)


def _cell(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


# The per-row arrays of the table, with how each is stored (f: float, NaN as null; i: int).
_ROW_FIELDS: tuple[tuple[str, str], ...] = (
    ("azimuth_index", "i"), ("station", "i"), ("r_mm", "f"), ("theta_deg", "f"), ("theta_ref_deg", "f"),
    ("commanded_deg", "f"), ("twist_deg", "f"), ("twist_std_deg", "f"), ("twist_u_deg", "f"),
    ("twist_u95_deg", "f"), ("twist_dof", "f"), ("n_used", "i"), ("n_rejected", "i"), ("flap_axis_mm", "f"),
    ("flap_axis_u95_mm", "f"), ("inplane_mm", "f"), ("inplane_u95_mm", "f"), ("chord_scale", "f"),
)  # fmt: skip
_SAMPLE_FIELDS: tuple[tuple[str, str], ...] = (
    ("revolution", "i"), ("azimuth_index", "i"), ("station", "i"), ("theta_deg", "f"), ("twist_deg", "f"),
    ("flap_axis_mm", "f"), ("inplane_mm", "f"),
)  # fmt: skip


@dataclass(frozen=True)
class TorsionTable(FixedColumns):
    """A measurement session's elastic twist: ``rows`` (name -> (N,) array, one entry per station
    and azimuth index, sorted by azimuth then station; names as :data:`_ROW_FIELDS`),
    ``samples`` (per frame and station, with ``used`` by the 2-sigma rejection), the laws per
    station, the span fit per azimuth, and what was missing (``single``: frames per station
    with one chord position seen; ``missing_reference``: (station, azimuth_index) measured
    but not in the reference)."""

    KIND: ClassVar[str] = "torsion"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("azimuth_index", "", "the azimuth trigger's index i"),
        Column("azimuth_deg", "deg", "psi = azimuth0_deg + i * 360 / azimuths_per_rev"),
        Column("station", "", "the torsion station: 1, 2, ... from the hub outwards on its blade"),
        Column("blade", "", "the station's blade"),
        Column("fore_marker_id", "", "the station's marker nearest the leading edge"),
        Column("aft_marker_id", "", "the station's marker nearest the trailing edge"),
        Column("r_mm", "mm", "mean distance of the section's pitch-axis point from the shaft axis"),
        Column(
            "section_r_mm",
            "mm",
            "the radius of the section the twist is of, from the layout (the "
            "markers' radii weighted by their part in the chord line)",
        ),
        Column("r_over_R", "1", "r_mm over the tip radius"),
        Column(
            "theta_deg",
            "deg",
            "mean section pitch: the chord line's angle about the span, nose up "
            "positive, hub frame, the local flap slope removed",
        ),
        Column(
            "theta_ref_deg",
            "deg",
            "the reference session's section pitch at this station and azimuth: its law to 1/rev",
        ),
        Column("commanded_deg", "deg", "commanded pitch collective + cyclic cos psi, minus the reference's"),
        Column(
            "twist_deg",
            "deg",
            "mean elastic twist theta - theta_ref - commanded_deg over the kept "
            "revolutions (2-sigma rejection)",
        ),
        Column(
            "twist_std_deg", "deg", "standard deviation (ddof 1) of the kept revolutions' twist; 0 for one"
        ),
        Column(
            "twist_u95_deg",
            "deg",
            "expanded uncertainty (95 %, type A: the mean's and the reference's, "
            "Student t); empty when a side has one revolution",
        ),
        Column("n_used", "", "revolutions kept by the 2-sigma rejection"),
        Column("n_rejected", "", "revolutions rejected by it"),
        Column("flap_axis_mm", "mm", "mean flap of the pitch-axis point: hub Z minus the reference's"),
        Column("flap_axis_u95_mm", "mm", "its expanded uncertainty (95 %, type A)"),
        Column(
            "inplane_mm",
            "mm",
            "mean in-plane offset of the pitch-axis point from the reference's, "
            "along the direction of rotation (positive: leads)",
        ),
        Column("inplane_u95_mm", "mm", "its expanded uncertainty (95 %, type A)"),
        Column(
            "chord_scale",
            "1",
            "mean measured chordwise distance of the markers over the layout's (1: as drawn)",
        ),
        Column(
            "twist_law_deg",
            "deg",
            "the station's harmonic law of twist against azimuth, at psi; empty without a fit",
        ),
        Column(
            "span_root_deg",
            "deg",
            "this azimuth's first-mode fit along the span: twist at the root "
            "(hinge) t_root; empty without a fit",
        ),
        Column(
            "span_tip_deg",
            "deg",
            "... and the mode's twist at the tip t_tip, twist(r) = t_root + t_tip "
            "sin(pi x / 2), x = (r - hinge) / (R - hinge)",
        ),
        Column("span_fit_deg", "deg", "that fit at the station's section radius (the layout's)"),
    )

    stations: tuple[TorsionStation, ...]
    commanded: CommandedPitch
    reference_commanded: CommandedPitch
    tip_radius_mm: float
    hinge_offset_mm: float
    azimuths_per_rev: int
    azimuth0_deg: float
    rows_data: dict[str, NDArray[Any]]
    samples: dict[str, NDArray[Any]]
    samples_used: NDArray[np.bool_]
    laws: tuple[StationLaw, ...]
    span: tuple[SpanFit, ...]
    single: dict[int, int]
    missing_reference: tuple[tuple[int, int], ...]
    reference_model: str = "law"

    def __len__(self) -> int:
        return int(self.rows_data["azimuth_index"].size)

    def station(self, number: int) -> TorsionStation:
        for st in self.stations:
            if st.station == number:
                return st
        raise KeyError(f"no torsion station {number}")

    def azimuth_deg(self, azimuth_index: NDArray[np.int64]) -> F64:
        return np.asarray(
            self.azimuth0_deg + azimuth_index * (360.0 / self.azimuths_per_rev), dtype=np.float64
        )

    def rows(self) -> list[Row]:
        """torsion.csv: one row per azimuth and station."""
        d = self.rows_data
        psi = self.azimuth_deg(d["azimuth_index"])
        laws = {law.station: law for law in self.laws}
        spans = {s.azimuth_index: s for s in self.span}
        out: list[Row] = []
        for i in range(len(self)):
            st = self.station(int(d["station"][i]))
            az = int(d["azimuth_index"][i])
            law = laws.get(st.station)
            span = spans.get(az)
            at_r = (
                span.evaluate(np.array([st.radius_mm]), hinge_offset_mm=self.hinge_offset_mm,
                              tip_radius_mm=self.tip_radius_mm)[0]
                if span is not None else math.nan
            )  # fmt: skip
            out.append(
                {
                    "azimuth_index": az,
                    "azimuth_deg": float(psi[i]),
                    "station": st.station,
                    "blade": st.blade,
                    "fore_marker_id": st.fore_id,
                    "aft_marker_id": st.aft_id,
                    "r_mm": float(d["r_mm"][i]),
                    "r_over_R": float(d["r_mm"][i]) / self.tip_radius_mm,
                    "section_r_mm": st.radius_mm,
                    "theta_deg": float(d["theta_deg"][i]),
                    "theta_ref_deg": float(d["theta_ref_deg"][i]),
                    "commanded_deg": float(d["commanded_deg"][i]),
                    "twist_deg": float(d["twist_deg"][i]),
                    "twist_std_deg": float(d["twist_std_deg"][i]),
                    "twist_u95_deg": _cell(float(d["twist_u95_deg"][i])),
                    "n_used": int(d["n_used"][i]),
                    "n_rejected": int(d["n_rejected"][i]),
                    "flap_axis_mm": float(d["flap_axis_mm"][i]),
                    "flap_axis_u95_mm": _cell(float(d["flap_axis_u95_mm"][i])),
                    "inplane_mm": float(d["inplane_mm"][i]),
                    "inplane_u95_mm": _cell(float(d["inplane_u95_mm"][i])),
                    "chord_scale": float(d["chord_scale"][i]),
                    "twist_law_deg": None
                    if law is None
                    else _cell(float(law.evaluate(np.array([psi[i]]))[0])),
                    "span_root_deg": None if span is None else span.root_deg,
                    "span_tip_deg": None if span is None else span.tip_deg,
                    "span_fit_deg": _cell(float(at_r)),
                }
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        def pack(fields: tuple[tuple[str, str], ...], data: dict[str, NDArray[Any]]) -> dict[str, Any]:
            return {k: int_list(data[k]) if t == "i" else _floats(data[k]) for k, t in fields}

        return {
            "stations": [s.to_dict() for s in self.stations],
            "commanded": self.commanded.to_dict(),
            "reference_commanded": self.reference_commanded.to_dict(),
            "commanded_model": "collective_deg + cyclic_deg cos(psi)",
            "tip_radius_mm": self.tip_radius_mm,
            "hinge_offset_mm": self.hinge_offset_mm,
            "azimuths_per_rev": self.azimuths_per_rev,
            "azimuth0_deg": self.azimuth0_deg,
            "mode_shape": MODE_SHAPE,
            "rows": pack(_ROW_FIELDS, self.rows_data),
            "samples": {**pack(_SAMPLE_FIELDS, self.samples), "used": [bool(u) for u in self.samples_used]},
            "laws": [law.to_dict() for law in self.laws],
            "span": [s.to_dict() for s in self.span],
            "single": {str(k): int(v) for k, v in sorted(self.single.items())},
            "missing_reference": [list(k) for k in self.missing_reference],
            "reference_model": self.reference_model,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TorsionTable:
        """The table :meth:`to_dict` wrote."""

        def unpack(fields: tuple[tuple[str, str], ...], src: Mapping[str, Any]) -> dict[str, NDArray[Any]]:
            return {k: np.array(src[k], dtype=np.int64) if t == "i" else _array(src[k]) for k, t in fields}

        s = data["samples"]
        return cls(
            stations=tuple(TorsionStation.from_dict(x) for x in data["stations"]),
            commanded=CommandedPitch.from_dict(data["commanded"]),
            reference_commanded=CommandedPitch.from_dict(data["reference_commanded"]),
            tip_radius_mm=float(data["tip_radius_mm"]),
            hinge_offset_mm=float(data["hinge_offset_mm"]),
            azimuths_per_rev=int(data["azimuths_per_rev"]),
            azimuth0_deg=float(data["azimuth0_deg"]),
            rows_data=unpack(_ROW_FIELDS, data["rows"]),
            samples=unpack(_SAMPLE_FIELDS, s),
            samples_used=np.array(s["used"], dtype=np.bool_),
            laws=tuple(StationLaw.from_dict(x) for x in data["laws"]),
            span=tuple(SpanFit.from_dict(x) for x in data["span"]),
            single={int(k): int(v) for k, v in dict(data["single"]).items()},
            missing_reference=tuple((int(a), int(b)) for a, b in data["missing_reference"]),
            reference_model=str(data["reference_model"]),
        )


def torsion_table(
    measured: SectionSamples,
    reference: SectionSamples,
    stations: Sequence[TorsionStation],
    *,
    commanded: CommandedPitch,
    reference_commanded: CommandedPitch,
    tip_radius_mm: float,
    hinge_offset_mm: float,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    k_sigma: float = 2.0,
    reference_model: str = "law",
) -> TorsionTable:
    """A measurement session's twist against the reference's sections (see the module docstring).

    ``reference_model``: ``law`` (default), the reference's pitch at a station as its law
    against azimuth to 1/rev fitted to all its samples (the module docstring says why);
    ``azimuth``, its mean at the same azimuth alone. Raises FitError ``too_few_points`` when
    the session has no section, ``no_reference`` when no station and azimuth it measured is in
    the reference.
    """
    if reference_model not in ("law", "azimuth"):
        raise ValueError(f"reference_model must be 'law' or 'azimuth', not {reference_model!r}")
    if len(measured) == 0:
        raise FitError("too_few_points", "no frame shows two chord positions of a torsion station")
    ref = reference_means(reference, k_sigma)
    ref_laws = (
        reference_laws(reference, azimuths_per_rev=azimuths_per_rev, azimuth0_deg=azimuth0_deg)
        if reference_model == "law"
        else {}
    )
    step = 360.0 / azimuths_per_rev
    psi_all = np.asarray(azimuth0_deg + measured.azimuth_index * step, dtype=np.float64)
    cmd_all = commanded.at(psi_all) - reference_commanded.at(psi_all)
    keys = np.column_stack([measured.azimuth_index, measured.station])
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    rows: dict[str, list[float]] = {k: [] for k, _ in _ROW_FIELDS}
    twist_all = np.full(len(measured), np.nan)
    flap_all = np.full(len(measured), np.nan)
    inplane_all = np.full(len(measured), np.nan)
    used_all = np.zeros(len(measured), dtype=np.bool_)
    missing: list[tuple[int, int]] = []
    for g in range(uniq.shape[0]):
        az, st = int(uniq[g, 0]), int(uniq[g, 1])
        idx = np.flatnonzero(inverse == g)
        r = ref.get((st, az))
        if r is None:
            missing.append((st, az))
            continue
        theta_ref, u_ref, dof_ref, p_ref, pu_ref, n_ref = r
        ref_law = ref_laws.get(st)
        if ref_law is not None:
            theta_ref, u_ref = ref_law.at(azimuth0_deg + az * step)
            dof_ref = float(ref_law.dof)
        dof_p = float(n_ref - 1)
        twist = measured.theta_deg[idx] - theta_ref - cmd_all[idx]
        flap = measured.point_mm[idx, 2] - p_ref[2]
        inplane = np.einsum("ij,ij->i", measured.point_mm[idx] - p_ref, measured.motion[idx])
        c = sigma_clip(twist, k_sigma=k_sigma)
        kept = c.used
        n = c.n_used
        u_t, dof_t = combine([(c.se if n >= 2 else math.nan, float(n - 1)), (u_ref, dof_ref)])
        mean_m = measured.motion[idx][kept].mean(axis=0)
        u_f, dof_f = combine([(_se(flap[kept]), float(n - 1)), (float(pu_ref[2]), dof_p)])
        u_ref_inplane = float(np.sqrt(np.sum((pu_ref * mean_m) ** 2)))
        u_i, dof_i = combine([(_se(inplane[kept]), float(n - 1)), (u_ref_inplane, dof_p)])
        twist_all[idx], flap_all[idx], inplane_all[idx] = twist, flap, inplane
        used_all[idx] = kept
        values = {
            "azimuth_index": az, "station": st,
            "r_mm": float(np.hypot(*measured.point_mm[idx][kept, :2].T).mean()),
            "theta_deg": float(measured.theta_deg[idx][kept].mean()), "theta_ref_deg": theta_ref,
            "commanded_deg": float(cmd_all[idx][0]), "twist_deg": c.mean, "twist_std_deg": c.std,
            "twist_u_deg": u_t, "twist_u95_deg": u95(u_t, dof_t), "twist_dof": min(dof_t, MAX_DOF), "n_used": n, "n_rejected": c.n_rejected,
            "flap_axis_mm": float(flap[kept].mean()), "flap_axis_u95_mm": u95(u_f, dof_f),
            "inplane_mm": float(inplane[kept].mean()), "inplane_u95_mm": u95(u_i, dof_i),
            "chord_scale": float(measured.chord_scale[idx][kept].mean()),
        }  # fmt: skip
        for k, v in values.items():
            rows[k].append(v)
    if not rows["azimuth_index"]:
        raise FitError("no_reference", "no torsion station and azimuth of the session is in the reference")
    rows_data: dict[str, NDArray[Any]] = {
        k: np.array(rows[k], dtype=np.int64 if t == "i" else np.float64) for k, t in _ROW_FIELDS
    }
    has = np.isfinite(twist_all)
    laws = []
    for spec in stations:
        sel = has & (measured.station == spec.station)
        dc = commanded.cyclic_deg - reference_commanded.cyclic_deg
        if sel.any():
            laws.append(station_law(spec.station, psi_all[sel], twist_all[sel], azimuths_per_rev=azimuths_per_rev,
                                    commanded_1rev_deg=(dc, 0.0)))  # fmt: skip
    spans = []
    section_r = {spec.station: spec.radius_mm for spec in stations}
    for az in np.unique(rows_data["azimuth_index"]):
        sel = rows_data["azimuth_index"] == az
        dof = rows_data["twist_dof"][sel]
        radii = np.array([section_r[int(s)] for s in rows_data["station"][sel]])
        spans.append(
            span_fit(int(az), float(azimuth0_deg + az * step), radii, rows_data["twist_deg"][sel],
                     rows_data["twist_u_deg"][sel], dof, hinge_offset_mm=hinge_offset_mm, tip_radius_mm=tip_radius_mm)
        )  # fmt: skip
    samples: dict[str, NDArray[Any]] = {
        "revolution": measured.revolution[has], "azimuth_index": measured.azimuth_index[has],
        "station": measured.station[has], "theta_deg": measured.theta_deg[has], "twist_deg": twist_all[has],
        "flap_axis_mm": flap_all[has], "inplane_mm": inplane_all[has],
    }  # fmt: skip
    return TorsionTable(
        stations=tuple(stations),
        commanded=commanded,
        reference_commanded=reference_commanded,
        tip_radius_mm=float(tip_radius_mm),
        hinge_offset_mm=float(hinge_offset_mm),
        azimuths_per_rev=int(azimuths_per_rev),
        azimuth0_deg=float(azimuth0_deg),
        rows_data=rows_data,
        samples=samples,
        samples_used=used_all[has],
        laws=tuple(laws),
        span=tuple(spans),
        single=dict(measured.single),
        missing_reference=tuple(missing),
        reference_model=reference_model,
    )


def _se(x: F64) -> float:
    return float(x.std(ddof=1) / math.sqrt(x.size)) if x.size >= 2 else math.nan
