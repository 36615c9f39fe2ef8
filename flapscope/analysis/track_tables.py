"""The blade comparisons as results: rotor.json (and rotor.csv), track.csv, track_harmonics.csv.

:class:`RotorResult` is a session's comparison of its marked blades
(:func:`flapscope.analysis.track.rotor_comparison`): its JSON is rotor.json, its table
rotor.csv one row a blade; :class:`TrackTable` (track.csv: one row per disk azimuth and
blade) and :class:`TrackHarmonics` (track_harmonics.csv: one row per blade and harmonic of
its split) are views of the same JSON. docs/formats.md records track.csv's first columns
and rotor.json's first keys as part of the public contract.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Self

from flapscope.analysis.track import (
    SPLIT_HARMONICS,
    BladeInput,
    Comparison,
    RotorGeometry,
    paper_angle_deg,
    rotor_comparison,
)
from flapscope.analysis.u95 import U95_METHOD, within_noise
from flapscope.formats.tables import Column, FixedColumns, Row

ROTOR_FORMAT = "flapscope.rotor/1"

#: rotor.json's per-blade keys, in order (the first five are formats.md's contract).
BLADE_KEYS: tuple[Column, ...] = (
    Column("blade", "", "the blade, 0 the lowest-numbered marked blade"),
    Column(
        "cone_deg",
        "deg",
        "beta0 of beta(psi) = atan2(h(r_s, psi), r_s - e) = beta0 + beta1c cos psi + beta1s sin psi + ...",
    ),
    Column("beta_1c_deg", "deg", "beta1c, psi the blade's own azimuth"),
    Column("beta_1s_deg", "deg", "beta1s"),
    Column(
        "cone_u95_deg",
        "deg",
        "the cone's U95 (type A over revolutions, Student t); empty with one revolution",
    ),
    Column("beta_1c_u95_deg", "deg", "beta1c's U95"),
    Column("beta_1s_u95_deg", "deg", "beta1s's U95"),
    Column("beta_2c_deg", "deg", "beta2c (the 2/rev cosine), empty with too few azimuths"),
    Column("beta_2s_deg", "deg", "beta2s"),
    Column("azimuths", "", "the blade's azimuths with a mode fit (the angles fitted)"),
    Column(
        "track_mm", "mm", "the blade's height at the station minus the blades' mean, averaged round the disk"
    ),
    Column("track_u95_mm", "mm", "track_mm's U95"),
    Column("split_mm", "mm", "the same against the reference blade (the blades' mean when none is chosen)"),
    Column("split_u95_mm", "mm", "split_mm's U95"),
    Column("within_noise", "", "true when abs(split_mm) is under its U95: the split is not shown to be real"),
    Column(
        "lag_deg",
        "deg",
        "the blade's lead-lag (positive leading, relative to its own in the reference) round the disk",
    ),
    Column("lag_u95_deg", "deg", "lag_deg's U95"),
    Column("lag_split_deg", "deg", "lag_deg minus the blades' mean (or the reference blade's)"),
    Column("lag_split_u95_deg", "deg", "lag_split_deg's U95"),
    Column("lag_within_noise", "", "true when abs(lag_split_deg) is under its U95"),
    Column(
        "cone_paper_deg",
        "deg",
        "the paper's Table 3 conversion (eq. 19) of the mean station flap: 2 arcsin(h / 2 L), L = r_s - e",
    ),
    Column("split_angle_paper_deg", "deg", "the same conversion of split_mm, signed"),
    Column("split_angle_u95_deg", "deg", "the same conversion of split_u95_mm"),
)
TPP_KEYS = ("cone_deg", "tilt_1c_deg", "tilt_1s_deg", "cone_u95_deg", "tilt_1c_u95_deg", "tilt_1s_u95_deg",
            "tilt_deg", "tilt_u95_deg", "tilt_azimuth_deg")  # fmt: skip

TRACK_COLUMNS: tuple[Column, ...] = (
    Column("azimuth_index", "", "the disk azimuth index j: each row compares the blades at psi_j"),
    Column("azimuth_deg", "deg", "psi_j = azimuth0_deg + j * 360 / azimuths_per_rev: the place on the disk"),
    Column("blade", "", "the blade, when it is itself at psi_j (its own azimuth)"),
    Column(
        "station_r_mm",
        "mm",
        "r_s, the station's distance from the shaft axis (0.95 R unless campaign.json track says)",
    ),
    Column(
        "tip_flap_mm",
        "mm",
        "the blade's flap at r_s there (its mode fit; interpolated when 360 / B is not a whole number of trigger steps)",
    ),
    Column("track_mm", "mm", "tip_flap_mm minus the marked blades' mean at psi_j"),
    Column(
        "track_u95_mm", "mm", "track_mm's U95 (type A over revolutions, Student t); empty with one revolution"
    ),
    Column(
        "lag_deg",
        "deg",
        "the blade's lead-lag there (positive leading, relative to its own in the reference)",
    ),
    Column("within_noise", "", "true when abs(track_mm) is under its U95"),
    Column(
        "split_mm", "mm", "tip_flap_mm minus the reference blade's (the blades' mean when none is chosen)"
    ),
    Column("split_u95_mm", "mm", "split_mm's U95"),
    Column("split_within_noise", "", "true when abs(split_mm) is under its U95"),
    Column("lag_split_deg", "deg", "lag_deg minus the blades' mean at psi_j"),
    Column("lag_u95_deg", "deg", "lag_deg's U95"),
    Column(
        "track_angle_paper_deg",
        "deg",
        "the paper's Table 3 conversion (eq. 19) of track_mm, signed: 2 arcsin(abs(dh) / 2 L), L = r_s - e",
    ),
    Column(
        "interpolated",
        "",
        "true when the blade is not at psi_j at any trigger and its values are its series'",
    ),
)

HARMONIC_COLUMNS: tuple[Column, ...] = (
    Column("blade", "", "the blade"),
    Column("k", "", "the harmonic of the blade's split round the disk: 0 its mean, k per revolution"),
    Column("cos_mm", "mm", "c_k of split(psi) = sum_k c_k cos k psi + s_k sin k psi"),
    Column("sin_mm", "mm", "s_k (0 for k = 0)"),
    Column("amplitude_mm", "mm", "hypot(c_k, s_k) (abs(c_0) for k = 0)"),
    Column("phase_deg", "deg", "where harmonic k peaks: atan2(s_k, c_k) / k, the split's place on the disk"),
    Column("amplitude_u95_mm", "mm", "amplitude_mm's U95"),
    Column("within_noise", "", "true when amplitude_mm is under its U95"),
)


def _r(x: float | None, digits: int = 12) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _blade_doc(c: Comparison, b: int, lever: float) -> dict[str, Any]:
    split, split_u = c.get("split_mean", b), c.u("split_mean", b)
    lag_split, lag_split_u = c.get("lag_split_mean", b), c.u("lag_split_mean", b)
    tips = [v for k, v in c.values.items() if k[0] == "tip" and k[2] == b]
    mean_tip = sum(tips) / len(tips) if tips else None
    az = c.get("azimuths", b)
    doc: dict[str, Any] = {
        "blade": b,
        "cone_deg": c.get("cone", b),
        "beta_1c_deg": c.get("b1c", b),
        "beta_1s_deg": c.get("b1s", b),
        "cone_u95_deg": c.u("cone", b),
        "beta_1c_u95_deg": c.u("b1c", b),
        "beta_1s_u95_deg": c.u("b1s", b),
        "beta_2c_deg": c.get("b2c", b),
        "beta_2s_deg": c.get("b2s", b),
        "azimuths": None if az is None else int(az),
        "track_mm": c.get("track_mean", b),
        "track_u95_mm": c.u("track_mean", b),
        "split_mm": split,
        "split_u95_mm": split_u,
        "within_noise": within_noise(split, split_u),
        "lag_deg": c.get("lag_mean", b),
        "lag_u95_deg": c.u("lag_mean", b),
        "lag_split_deg": lag_split,
        "lag_split_u95_deg": lag_split_u,
        "lag_within_noise": within_noise(lag_split, lag_split_u),
        "cone_paper_deg": paper_angle_deg(mean_tip, lever),
        "split_angle_paper_deg": paper_angle_deg(split, lever),
        "split_angle_u95_deg": paper_angle_deg(split_u, lever),
    }
    return {k: (_r(v) if isinstance(v, float) else v) for k, v in doc.items()}


def _tpp_doc(c: Comparison) -> dict[str, Any]:
    c1, s1 = c.get("tpp_1c"), c.get("tpp_1s")
    return {
        "cone_deg": c.get("tpp_cone"),
        "tilt_1c_deg": c1,
        "tilt_1s_deg": s1,
        "cone_u95_deg": c.u("tpp_cone"),
        "tilt_1c_u95_deg": c.u("tpp_1c"),
        "tilt_1s_u95_deg": c.u("tpp_1s"),
        "tilt_deg": c.get("tpp_tilt"),
        "tilt_u95_deg": c.u("tpp_tilt"),
        "tilt_azimuth_deg": None if c1 is None or s1 is None else math.degrees(math.atan2(s1, c1)),
    }


@dataclass(frozen=True)
class RotorResult(FixedColumns):
    """A session's marked blades compared (rotor.json; rotor.csv one row a blade)."""

    KIND: ClassVar[str] = "rotor"
    COLUMNS: ClassVar[tuple[Column, ...]] = BLADE_KEYS

    doc: Mapping[str, Any]

    @property
    def blades(self) -> list[dict[str, Any]]:
        return list(self.doc["blades"])

    @property
    def tip_path_plane(self) -> dict[str, Any]:
        return dict(self.doc["tip_path_plane"])

    def rows(self) -> list[Row]:
        return [{c.name: b.get(c.name) for c in BLADE_KEYS} for b in self.doc["blades"]]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.doc)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RotorResult:
        if data.get("format") != ROTOR_FORMAT:
            raise ValueError(f"rotor.json: format {data.get('format')!r}, expected {ROTOR_FORMAT!r}")
        return cls(dict(data))


@dataclass(frozen=True)
class _RotorView(FixedColumns):
    rotor: RotorResult

    def to_dict(self) -> dict[str, Any]:
        return self.rotor.to_dict()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        return cls(RotorResult.from_dict(data))


@dataclass(frozen=True)
class TrackTable(_RotorView):
    """track.csv: one row per disk azimuth and blade, the blade at that place on the disk."""

    KIND: ClassVar[str] = "track"
    COLUMNS: ClassVar[tuple[Column, ...]] = TRACK_COLUMNS

    def rows(self) -> list[Row]:
        return [{c.name: r.get(c.name) for c in TRACK_COLUMNS} for r in self.rotor.doc["track"]]


@dataclass(frozen=True)
class TrackHarmonics(_RotorView):
    """track_harmonics.csv: each blade's split round the disk, harmonic by harmonic."""

    KIND: ClassVar[str] = "track_harmonics"
    COLUMNS: ClassVar[tuple[Column, ...]] = HARMONIC_COLUMNS

    def rows(self) -> list[Row]:
        return [{c.name: r.get(c.name) for c in HARMONIC_COLUMNS} for r in self.rotor.doc["harmonics"]]


def rotor_result(
    blades: Sequence[BladeInput],
    geo: RotorGeometry,
    *,
    station_r_over_R: float,
    reference_blade: int | None = None,
) -> RotorResult:
    """The comparison of ``blades`` at r_s = station_r_over_R R as a result (rotor.json)."""
    r_s = station_r_over_R * geo.tip_radius_mm
    c = rotor_comparison(blades, geo, station_r_mm=r_s, reference_blade=reference_blade)
    lever = r_s - geo.hinge_offset_mm
    ids = sorted(bi.blade for bi in blades)
    track: list[dict[str, Any]] = []
    for j in range(geo.azimuths_per_rev):
        for b in ids:
            if c.get("tip", j, b) is None:
                continue
            t, tu = c.get("track", j, b), c.u("track", j, b)
            s, su = c.get("split", j, b), c.u("split", j, b)
            track.append(
                {
                    "azimuth_index": j,
                    "azimuth_deg": geo.psi(j),
                    "blade": b,
                    "station_r_mm": r_s,
                    "tip_flap_mm": c.get("tip", j, b),
                    "track_mm": t,
                    "track_u95_mm": tu,
                    "lag_deg": c.get("lag", j, b),
                    "within_noise": within_noise(t, tu),
                    "split_mm": s,
                    "split_u95_mm": su,
                    "split_within_noise": within_noise(s, su),
                    "lag_split_deg": c.get("lag_split", j, b),
                    "lag_u95_deg": c.u("lag", j, b),
                    "track_angle_paper_deg": paper_angle_deg(t, lever),
                    "interpolated": bool(c.interpolated.get(("tip", j, b), False)),
                }
            )
    harmonics: list[dict[str, Any]] = []
    for b in ids:
        for k in range(SPLIT_HARMONICS + 1):
            a = c.get("ha", b, k)
            if a is None:
                continue
            cs, sn = c.get("hc", b, k) or 0.0, c.get("hs", b, k) or 0.0
            au = c.u("ha", b, k)
            harmonics.append(
                {
                    "blade": b,
                    "k": k,
                    "cos_mm": cs,
                    "sin_mm": sn,
                    "amplitude_mm": a,
                    "phase_deg": 0.0 if k == 0 else math.degrees(math.atan2(sn, cs)) / k,
                    "amplitude_u95_mm": au,
                    "within_noise": within_noise(a, au),
                }
            )
    doc = {
        "format": ROTOR_FORMAT,
        "blades": [_blade_doc(c, b, lever) for b in ids],
        "tip_path_plane": _tpp_doc(c),
        "station_r_mm": r_s,
        "station_r_over_R": station_r_over_R,
        "hinge_offset_mm": geo.hinge_offset_mm,
        "tip_radius_mm": geo.tip_radius_mm,
        "blade_count": geo.blade_count,
        "azimuths_per_rev": geo.azimuths_per_rev,
        "azimuth0_deg": geo.azimuth0_deg,
        "reference": "mean" if reference_blade is None else reference_blade,
        "u95": {"method": U95_METHOD, "revolutions": c.revolutions},
        "angles": "beta(psi) = atan2(h(r_s, psi), r_s - e), h the blade's mode fit at r_s, psi its own azimuth",
        "track": track,
        "harmonics": harmonics,
    }
    return RotorResult(doc)


__all__ = ["BLADE_KEYS", "ROTOR_FORMAT", "RotorResult", "TrackHarmonics", "TrackTable", "rotor_result"]
