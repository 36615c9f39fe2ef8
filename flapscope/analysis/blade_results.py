"""Every marked blade's own results: flap per azimuth and marker, mode fits, time laws, lead-lag.

A session's flap.csv, modes.csv, laws.json and leadlag.csv are blade 0's (the
lowest-numbered marked blade), as formats.md and the one-blade campaigns have them. With
several marked blades each blade has the same four, computed the same way from its own
markers (:class:`BladeResult`); :class:`BladeResults` holds them all (its JSON, the
``blades`` kind) and its table, blades.csv, one row a blade. The per-blade tables are views
of the same JSON, each the one-blade table's columns with ``blade`` (and the blade's own
azimuth) appended: flap_blades.csv, modes_blades.csv, laws_blades.csv, leadlag_blades.csv.

Blade b is at psi + b * 360 / B in the direction of rotation, psi the azimuth index's
(blade 0's). Its time laws' phases and its lead-lag are taken against its own azimuth.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Self

from flapscope.analysis.laws import TimeLaws
from flapscope.analysis.modes import ModeSet
from flapscope.formats.tables import Column, FixedColumns, Row, expand_columns
from flapscope.rotor.flap import FlapTable
from flapscope.rotor.leadlag import LeadLagTable

_BLADE = Column("blade", "", "the blade (campaign.json markers[].blade), 0 the lowest-numbered marked blade")
_BLADE_PSI = Column(
    "blade_azimuth_deg",
    "deg",
    "the blade's own azimuth at the row's azimuth index: azimuth_deg + (blade - b0) * 360 / B, b0 the first marked",
)


@dataclass(frozen=True)
class BladeResult:
    """One blade's flap table, mode fits, time laws and lead-lag (None where it has none:
    the reference session has no fits; a blade whose frames give no blade line no lead-lag)."""

    blade: int
    flap: FlapTable
    modes: ModeSet | None = None
    laws: TimeLaws | None = None
    leadlag: LeadLagTable | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "blade": self.blade,
            "flap": self.flap.to_dict(),
            "modes": None if self.modes is None else self.modes.to_dict(),
            "laws": None if self.laws is None else self.laws.to_dict(),
            "leadlag": None if self.leadlag is None else self.leadlag.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BladeResult:
        return cls(
            blade=int(data["blade"]),
            flap=FlapTable.from_dict(data["flap"]),
            modes=None if data.get("modes") is None else ModeSet.from_dict(data["modes"]),
            laws=None if data.get("laws") is None else TimeLaws.from_dict(data["laws"]),
            leadlag=None if data.get("leadlag") is None else LeadLagTable.from_dict(data["leadlag"]),
        )


@dataclass(frozen=True)
class BladeResults(FixedColumns):
    """Every marked blade's results, ascending by blade; naming: how the blade lines were
    named (:class:`flapscope.pipeline.blade_labels.BladeNaming`'s JSON), None with one blade.
    Its table, blades.csv: one row a blade."""

    KIND: ClassVar[str] = "blades"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        _BLADE,
        Column(
            "azimuth_offset_deg",
            "deg",
            "(blade - b0) * 360 / B: how far the blade is ahead of b0, the first marked blade",
        ),
        Column("markers", "", "markers of the blade with a flap row"),
        Column("azimuths", "", "azimuth indices with a flap row"),
        Column("flap_rows", "", "rows of the blade's flap table"),
        Column("mode_fits", "", "azimuths with a mode fit (empty in the reference session)"),
        Column("mode_rms_max_mm", "mm", "the largest mode-fit RMS over the azimuths; empty without fits"),
        Column("laws", "", "markers with a harmonic time law (empty in the reference session)"),
        Column("lag_mean_deg", "deg", "the blade's lead-lag averaged over the azimuths; empty without one"),
        Column(
            "named_by", "", "how the blades were told apart: guide, trigger or convention (one blade: empty)"
        ),
    )

    blades: tuple[BladeResult, ...]
    blade_count: int
    naming: Mapping[str, Any] | None = None

    def blade(self, b: int) -> BladeResult:
        for r in self.blades:
            if r.blade == b:
                return r
        raise KeyError(f"no results of blade {b}; the marked blades are {[r.blade for r in self.blades]}")

    def offset_deg(self, b: int) -> float:
        """How far blade ``b`` is ahead of the lowest-numbered marked blade (whose azimuth psi is)."""
        first = min((r.blade for r in self.blades), default=0)
        return (b - first) * 360.0 / self.blade_count

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for r in self.blades:
            fits = r.modes.fits if r.modes is not None else ()
            lag = r.leadlag
            out.append(
                {
                    "blade": r.blade,
                    "azimuth_offset_deg": self.offset_deg(r.blade),
                    "markers": len({int(m) for m in r.flap.marker_id}),
                    "azimuths": len({int(a) for a in r.flap.azimuth_index}),
                    "flap_rows": len(r.flap),
                    "mode_fits": None if r.modes is None else len(fits),
                    "mode_rms_max_mm": max((f.rms_mm for f in fits), default=None),
                    "laws": None if r.laws is None else sum(1 for law in r.laws.laws if law.harmonic_fit),
                    "lag_mean_deg": None
                    if lag is None or lag.lag_deg.size == 0
                    else float(lag.lag_deg.mean()),
                    "named_by": None if self.naming is None else str(self.naming.get("by")),
                }
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "blade_count": self.blade_count,
            "naming": None if self.naming is None else dict(self.naming),
            "blades": [r.to_dict() for r in self.blades],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BladeResults:
        return cls(
            blades=tuple(BladeResult.from_dict(d) for d in data["blades"]),
            blade_count=int(data["blade_count"]),
            naming=None if data.get("naming") is None else dict(data["naming"]),
        )


@dataclass(frozen=True)
class _BladeView(FixedColumns):
    """A table of every blade's results, made from (and stored as) :class:`BladeResults`' JSON."""

    results: BladeResults

    def to_dict(self) -> dict[str, Any]:
        return self.results.to_dict()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        return cls(BladeResults.from_dict(data))


@dataclass(frozen=True)
class FlapBlades(_BladeView):
    """flap_blades.csv: flap.csv's columns (its uncertainty too) for every marked blade's markers, then the blade."""

    KIND: ClassVar[str] = "flap_blades"
    COLUMNS: ClassVar[tuple[Column, ...]] = (*FlapTable.COLUMNS, _BLADE, _BLADE_PSI)

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for r in self.results.blades:
            off = self.results.offset_deg(r.blade)
            for row in r.flap.rows():
                out.append({**row, "blade": r.blade, "blade_azimuth_deg": float(row["azimuth_deg"]) + off})  # type: ignore[arg-type]
        return out


@dataclass(frozen=True)
class ModesBlades(_BladeView):
    """modes_blades.csv: modes.csv's columns for every marked blade, then the blade."""

    KIND: ClassVar[str] = "modes_blades"
    COLUMNS: ClassVar[tuple[Column, ...]] = (*ModeSet.COLUMNS, _BLADE, _BLADE_PSI)

    def _order(self) -> int:
        return max((r.modes.order for r in self.results.blades if r.modes is not None), default=4)

    def columns(self) -> tuple[Column, ...]:
        return expand_columns(self.COLUMNS, range(self._order() + 1))

    def rows(self) -> list[Row]:
        out: list[Row] = []
        names = [c.name for c in self.columns()]
        for r in self.results.blades:
            if r.modes is None:
                continue
            off = self.results.offset_deg(r.blade)
            for row in ModeSet(r.modes.fits, r.modes.failures, self._order()).rows():
                psi = row["azimuth_deg"]
                cells = {
                    **row,
                    "blade": r.blade,
                    "blade_azimuth_deg": None if psi is None else float(psi) + off,
                }  # type: ignore[arg-type]
                out.append({n: cells.get(n) for n in names})
        return out


@dataclass(frozen=True)
class LawsBlades(_BladeView):
    """laws_blades.csv: laws.csv's columns for every marked blade (phases against the blade's
    own azimuth), then the blade."""

    KIND: ClassVar[str] = "laws_blades"
    COLUMNS: ClassVar[tuple[Column, ...]] = (*TimeLaws.COLUMNS, _BLADE)

    def rows(self) -> list[Row]:
        return [
            {**row, "blade": r.blade}
            for r in self.results.blades
            if r.laws is not None
            for row in r.laws.rows()
        ]


@dataclass(frozen=True)
class LeadLagBlades(_BladeView):
    """leadlag_blades.csv: leadlag.csv's columns for every marked blade (against its own
    azimuth, relative to its own in the reference session), then the blade."""

    KIND: ClassVar[str] = "leadlag_blades"
    COLUMNS: ClassVar[tuple[Column, ...]] = (*LeadLagTable.COLUMNS, _BLADE, _BLADE_PSI)

    def rows(self) -> list[Row]:
        out: list[Row] = []
        for r in self.results.blades:
            if r.leadlag is None:
                continue
            off = self.results.offset_deg(r.blade)
            for row in r.leadlag.rows():
                out.append({**row, "blade": r.blade, "blade_azimuth_deg": float(row["azimuth_deg"]) + off})  # type: ignore[arg-type]
        return out


__all__ = ["BladeResult", "BladeResults", "FlapBlades", "LawsBlades", "LeadLagBlades", "ModesBlades"]
