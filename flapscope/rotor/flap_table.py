"""flap.csv's table: flap per azimuth and marker with its uncertainty, and the same with its budget.

:class:`FlapTable` is what :func:`flapscope.rotor.flap.compute_flap` gives and what
flap.csv holds (formats.md's nine columns, :data:`FLAP_CSV_COLUMNS`, then the flap's
standard and expanded uncertainty, docs/formats.md); :class:`FlapTableFull` is its wider
table with the flap's standard errors, its whole uncertainty budget and the paper's flap
angle (flap_full.csv).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from flapscope.formats.exports import FLAP_COLUMNS, FLAP_SPEC_COLUMNS
from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor._util import float_list, int_list
from flapscope.uncertainty import CALIBRATION, REFERENCE, SCATTER, Budget, Errors, Part, digest

#: The columns of flap.csv: formats.md's nine, then flap_u_mm and flap_u95_mm (docs/formats.md).
FLAP_CSV_COLUMNS = FLAP_COLUMNS

#: flap.csv's columns with their units and meaning, in formats.md's order.
FLAP_TABLE_COLUMNS: tuple[Column, ...] = (
    Column("azimuth_index", "", "the azimuth trigger's index i, 0 .. azimuths_per_rev - 1"),
    Column(
        "azimuth_deg", "deg", "psi = azimuth0_deg + i * 360 / azimuths_per_rev, in the direction of rotation"
    ),
    Column("marker_id", "", "the marker's id (campaign.json markers[].id)"),
    Column("r_mm", "mm", "the marker's mean distance from the shaft axis over the kept revolutions"),
    Column("r_over_R", "1", "r_mm over the tip radius R"),
    Column(
        "flap_mm",
        "mm",
        "mean flap (hub Z minus the reference's at the same azimuth and marker, up positive) of the kept "
        "revolutions; 0 in the reference session's own table",
    ),
    Column(
        "flap_std_mm",
        "mm",
        "standard deviation (ddof 1) of the kept revolutions' flap (in the reference's table: of its "
        "heights); 0 for one revolution",
    ),
    Column("n_used", "", "revolutions kept by the 2-sigma rejection"),
    Column("n_rejected", "", "revolutions rejected by it"),
)
assert tuple(c.name for c in FLAP_TABLE_COLUMNS) == FLAP_SPEC_COLUMNS

#: flap.csv's two trailing columns (docs/formats.md): the flap's uncertainty.
FLAP_U_COLUMNS: tuple[Column, ...] = (
    Column(
        "flap_u_mm",
        "mm",
        "the mean flap's standard uncertainty: its scatter over the revolutions (type A, with the "
        "reference's) and the calibration's (type B) through the flap's definition; empty when unknown "
        "(one revolution kept: never 0)",
    ),
    Column(
        "flap_u95_mm",
        "mm",
        "its expanded uncertainty at 95 %: flap_u_mm times Student's t at the effective degrees of freedom; "
        "flap_mm +- flap_u95_mm holds the true flap 95 % of the time; empty when unknown",
    ),
)

#: flap_full.csv's budget columns, after its standard errors.
FLAP_BUDGET_COLUMNS: tuple[Column, ...] = (
    *FLAP_U_COLUMNS,
    Column("flap_u_scatter_mm", "mm", "type A: the session's own scatter over its revolutions"),
    Column("flap_u_reference_mm", "mm", "type A: the reference session's, through the zero of flap"),
    Column(
        "flap_u_calibration_mm",
        "mm",
        "type B: the calibration's parameter covariance through triangulation, the hub frame and the "
        "reference subtraction; empty without a covariance",
    ),
    Column("flap_dof", "", "effective degrees of freedom (Welch-Satterthwaite); empty when infinite"),
    Column("flap_k95", "1", "the coverage factor: Student's t at flap_dof"),
    Column("flap_dominant", "", "the largest part: scatter, reference or calibration"),
    Column(
        "flap_angle_deg",
        "deg",
        "the paper's flap angle (its equation 19, law of cosines) of flap_mm at the marker's distance from "
        "the hinge, L = r_mm - hinge: 2 arcsin(flap / 2 L), signed as the flap",
    ),
    Column("flap_angle_u95_deg", "deg", "its expanded uncertainty at 95 %, from flap_u95_mm"),
)


@dataclass(frozen=True)
class FlapTable(FixedColumns):
    """Flap per (azimuth_index, marker_id), sorted by azimuth index then marker id: (n,) arrays.

    The columns of flap.csv (:data:`FLAP_CSV_COLUMNS`): azimuth_deg = azimuth0_deg +
    i * 360 / azimuths_per_rev; r_mm the mean distance from the axis of the kept samples;
    flap_mm the mean flap, flap_std_mm the scatter (ddof 1) of the kept samples (0.0 when
    one revolution is kept). Beyond the CSV: flap_se_mm, the mean's standard error from
    the scatter, sqrt(se^2 + se_ref^2) with se the skipped mean's standard error of
    :mod:`flapscope.rotor.stats` (about 1.16 std / sqrt(n_used) for a 2-sigma single
    pass on many revolutions; std / sqrt(n_used) would understate it) and se_ref the
    reference's; flap_se_prop_mm, the same propagated from the points' covariances along
    hub Z, inflated by the same factor for the rejection (None without covariances).
    errors: the flap's error as named parts (:mod:`flapscope.uncertainty`): its
    scatter, the reference's and the calibration's, with their correlations between
    rows (None: a table read from flap.csv alone; :meth:`uncertainty` then falls back on
    flap_se_mm). Its table (:meth:`rows`) is flap.csv: formats.md's nine columns, then
    flap_u_mm and flap_u95_mm; the standard errors and the budget are in :meth:`full`
    (flap_full.csv) and in :meth:`to_dict`.
    """

    KIND: ClassVar[str] = "flap"
    COLUMNS: ClassVar[tuple[Column, ...]] = (*FLAP_TABLE_COLUMNS, *FLAP_U_COLUMNS)

    azimuth_index: NDArray[np.int64]
    azimuth_deg: NDArray[np.float64]
    marker_id: NDArray[np.int64]
    r_mm: NDArray[np.float64]
    r_over_R: NDArray[np.float64]
    flap_mm: NDArray[np.float64]
    flap_std_mm: NDArray[np.float64]
    n_used: NDArray[np.int64]
    n_rejected: NDArray[np.int64]
    flap_se_mm: NDArray[np.float64]
    flap_se_prop_mm: NDArray[np.float64] | None
    tip_radius_mm: float
    errors: Errors | None = None
    hinge_offset_mm: float | None = None

    def __len__(self) -> int:
        return int(self.azimuth_index.size)

    def uncertainty(self) -> Errors:
        """The flap's errors: :attr:`errors`, or (without them) one type A part from flap_se_mm,
        rows independent, dof n_used - 1 (unknown for one revolution)."""
        if self.errors is not None:
            return self.errors
        name = f"{SCATTER}:" + digest(self.flap_mm, self.flap_se_mm)
        unknown = self.n_used < 2
        dof = np.asarray(self.n_used - 1.0, dtype=np.float64)
        part = Part(name, "A", SCATTER, np.diag(self.flap_se_mm), dof, unknown)
        return Errors(len(self), (part,))

    def budget(self) -> Budget:
        """Each row's uncertainty budget (:meth:`flapscope.uncertainty.Errors.budget`)."""
        return self.uncertainty().budget()

    def rows(self) -> list[Row]:
        """flap.csv: one dict a row with exactly the keys of :data:`FLAP_CSV_COLUMNS`, in that order."""
        b = self.budget()
        return [
            {**row, "flap_u_mm": _cell(b.u[i]), "flap_u95_mm": _cell(b.u95[i])}
            for i, row in enumerate(self._spec_rows())
        ]

    def _spec_rows(self) -> list[Row]:
        return [
            {
                "azimuth_index": int(self.azimuth_index[i]),
                "azimuth_deg": float(self.azimuth_deg[i]),
                "marker_id": int(self.marker_id[i]),
                "r_mm": float(self.r_mm[i]),
                "r_over_R": float(self.r_over_R[i]),
                "flap_mm": float(self.flap_mm[i]),
                "flap_std_mm": float(self.flap_std_mm[i]),
                "n_used": int(self.n_used[i]),
                "n_rejected": int(self.n_rejected[i]),
            }
            for i in range(len(self))
        ]

    def to_dict(self) -> dict[str, Any]:
        """Every column as a list, plus the tip radius: JSON-safe."""
        return {
            "tip_radius_mm": self.tip_radius_mm,
            "azimuth_index": int_list(self.azimuth_index),
            "azimuth_deg": float_list(self.azimuth_deg),
            "marker_id": int_list(self.marker_id),
            "r_mm": float_list(self.r_mm),
            "r_over_R": float_list(self.r_over_R),
            "flap_mm": float_list(self.flap_mm),
            "flap_std_mm": float_list(self.flap_std_mm),
            "n_used": int_list(self.n_used),
            "n_rejected": int_list(self.n_rejected),
            "flap_se_mm": float_list(self.flap_se_mm),
            "flap_se_prop_mm": None if self.flap_se_prop_mm is None else float_list(self.flap_se_prop_mm),
            "hinge_offset_mm": self.hinge_offset_mm,
            "errors": None if self.errors is None else self.errors.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FlapTable:
        """The table :meth:`to_dict` wrote, standard errors and errors included."""
        prop = data.get("flap_se_prop_mm")
        err = data.get("errors")
        hinge = data.get("hinge_offset_mm")
        return cls(
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            azimuth_deg=np.array(data["azimuth_deg"], dtype=np.float64),
            marker_id=np.array(data["marker_id"], dtype=np.int64),
            r_mm=np.array(data["r_mm"], dtype=np.float64),
            r_over_R=np.array(data["r_over_R"], dtype=np.float64),
            flap_mm=np.array(data["flap_mm"], dtype=np.float64),
            flap_std_mm=np.array(data["flap_std_mm"], dtype=np.float64),
            n_used=np.array(data["n_used"], dtype=np.int64),
            n_rejected=np.array(data["n_rejected"], dtype=np.int64),
            flap_se_mm=np.array(data["flap_se_mm"], dtype=np.float64),
            flap_se_prop_mm=None if prop is None else np.array(prop, dtype=np.float64),
            tip_radius_mm=float(data["tip_radius_mm"]),
            errors=None if err is None else Errors.from_dict(err),
            hinge_offset_mm=None if hinge is None else float(hinge),
        )

    def full(self) -> FlapTableFull:
        """The same table with its standard errors, budget and flap angle: flap_full.csv."""
        return FlapTableFull(self)

    @classmethod
    def from_rows(cls, rows: Sequence[Mapping[str, Any]], *, tip_radius_mm: float) -> FlapTable:
        """A table from flap.csv rows, formats.md's columns (the standard errors become
        flap_std_mm / sqrt(n_used); no errors, so :meth:`uncertainty` falls back on them)."""
        try:
            cols = {k: [r[k] for r in rows] for k in FLAP_SPEC_COLUMNS}
        except KeyError as exc:
            raise ValueError(f"FlapTable.from_rows: a row lacks {exc.args[0]!r}") from exc
        n_used = np.array(cols["n_used"], dtype=np.int64)
        std = np.array(cols["flap_std_mm"], dtype=np.float64)
        return cls(
            azimuth_index=np.array(cols["azimuth_index"], dtype=np.int64),
            azimuth_deg=np.array(cols["azimuth_deg"], dtype=np.float64),
            marker_id=np.array(cols["marker_id"], dtype=np.int64),
            r_mm=np.array(cols["r_mm"], dtype=np.float64),
            r_over_R=np.array(cols["r_over_R"], dtype=np.float64),
            flap_mm=np.array(cols["flap_mm"], dtype=np.float64),
            flap_std_mm=std,
            n_used=n_used,
            n_rejected=np.array(cols["n_rejected"], dtype=np.int64),
            flap_se_mm=std / np.sqrt(np.maximum(n_used, 1)),
            flap_se_prop_mm=None,
            tip_radius_mm=float(tip_radius_mm),
        )

    def at_azimuth(self, azimuth_index: int) -> FlapTable:
        """The rows of one azimuth index."""
        return self.select(self.azimuth_index == azimuth_index)

    def at_marker(self, marker_id: int) -> FlapTable:
        """The rows of one marker."""
        return self.select(self.marker_id == marker_id)

    def select(self, mask: NDArray[np.bool_]) -> FlapTable:
        """The rows where the (n,) bool ``mask`` is true (with their errors)."""
        return FlapTable(
            self.azimuth_index[mask],
            self.azimuth_deg[mask],
            self.marker_id[mask],
            self.r_mm[mask],
            self.r_over_R[mask],
            self.flap_mm[mask],
            self.flap_std_mm[mask],
            self.n_used[mask],
            self.n_rejected[mask],
            self.flap_se_mm[mask],
            None if self.flap_se_prop_mm is None else self.flap_se_prop_mm[mask],
            self.tip_radius_mm,
            None if self.errors is None else self.errors.select(mask),
            self.hinge_offset_mm,
        )


@dataclass(frozen=True)
class FlapTableFull(FixedColumns):
    """formats.md's nine flap columns, the flap's standard errors, then its budget and the paper's
    flap angle (flap_full.csv).

    Its JSON is the flap table's (:meth:`FlapTable.to_dict`); the flap angle needs the
    table's hinge offset (empty without it).
    """

    KIND: ClassVar[str] = "flap_full"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        *FLAP_TABLE_COLUMNS,
        Column(
            "flap_se_mm",
            "mm",
            "the mean flap's standard error from the scatter, the rejection and the reference's (in the "
            "reference's table: its heights')",
        ),
        Column(
            "flap_se_prop_mm",
            "mm",
            "the same propagated from the points' covariances along hub Z (the centres' noise: part of "
            "the scatter, not added to it again); empty without covariances",
        ),
        *FLAP_BUDGET_COLUMNS,
    )

    table: FlapTable

    def rows(self) -> list[Row]:
        t = self.table
        prop = t.flap_se_prop_mm
        b = t.budget()
        src = b.by_source
        nan = np.full(len(t), np.nan)
        angle, angle_u = self._angles(b)
        return [
            {
                **row,
                "flap_se_mm": float(t.flap_se_mm[i]),
                "flap_se_prop_mm": None if prop is None else float(prop[i]),
                "flap_u_mm": _cell(b.u[i]),
                "flap_u95_mm": _cell(b.u95[i]),
                "flap_u_scatter_mm": _cell(src.get(SCATTER, nan)[i]),
                "flap_u_reference_mm": _cell(src.get(REFERENCE, nan)[i]),
                "flap_u_calibration_mm": _cell(src.get(CALIBRATION, nan)[i]),
                "flap_dof": _cell(b.dof[i]),
                "flap_k95": _cell(b.k95[i]),
                "flap_dominant": b.dominant[i],
                "flap_angle_deg": _cell(angle[i]),
                "flap_angle_u95_deg": _cell(angle_u[i]),
            }
            for i, row in enumerate(t._spec_rows())
        ]

    def _angles(self, b: Budget) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The paper's flap angle 2 arcsin(h / 2 L), L = r - hinge, and its U95 (first order)."""
        t = self.table
        if t.hinge_offset_mm is None:
            nan = np.full(len(t), np.nan)
            return nan, nan.copy()
        length = t.r_mm - t.hinge_offset_mm
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(length > 0.0, t.flap_mm / (2.0 * length), np.nan)
            ok = np.abs(ratio) <= 1.0
            angle = np.where(ok, np.degrees(2.0 * np.arcsin(np.where(ok, ratio, 0.0))), np.nan)
            slope = np.where(
                ok, np.degrees(1.0 / (length * np.sqrt(1.0 - np.where(ok, ratio, 0.0) ** 2))), np.nan
            )
        return angle, slope * b.u95

    def to_dict(self) -> dict[str, Any]:
        return self.table.to_dict()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FlapTableFull:
        return cls(FlapTable.from_dict(data))


def _cell(v: float) -> float | None:
    """A float cell, None (an empty cell) where not finite."""
    f = float(v)
    return f if np.isfinite(f) else None
