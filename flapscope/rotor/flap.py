"""Flap per azimuth and marker: hub-frame Z minus the reference's, averaged over revolutions.

METHOD.md step 6 and formats.md (flap.csv): h = z' - z_ref at the same azimuth index and
marker, positive up; over the repeated revolutions, samples more than k sigma from the
mean are dropped (the paper's 2 sigma, section 3.2) and the rest averaged. Every row
says how many revolutions were used and rejected, and how uncertain its mean is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.rotor._util import float_list, int_list
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap_table import FLAP_CSV_COLUMNS, FLAP_TABLE_COLUMNS, FlapTable, FlapTableFull
from flapscope.rotor.hub import HubFrame
from flapscope.rotor.points import PointTable
from flapscope.rotor.stats import ClippedMean, sigma_clip
from flapscope.uncertainty import REFERENCE, SCATTER, Errors, Part, digest, scatter_factor

__all__ = [
    "FLAP_CSV_COLUMNS",
    "FLAP_TABLE_COLUMNS",
    "FlapResult",
    "FlapSamples",
    "FlapTable",
    "FlapTableFull",
    "ReferenceHeights",
    "compute_flap",
    "flap_from_rig",
    "reference_heights",
]


def _groups(points: PointTable) -> tuple[NDArray[np.int64], NDArray[np.int64], list[NDArray[np.intp]]]:
    """Distinct (azimuth_index, marker_id) keys, sorted, and the row indices of each."""
    keys = np.column_stack([points.azimuth_index, points.marker_id])
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(uniq.shape[0] + 1))
    rows = [order[bounds[g] : bounds[g + 1]] for g in range(uniq.shape[0])]
    return uniq[:, 0].astype(np.int64), uniq[:, 1].astype(np.int64), rows


def _radius(xyz: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(np.hypot(xyz[:, 0], xyz[:, 1]), dtype=np.float64)


@dataclass(frozen=True)
class ReferenceHeights:
    """The reference session's hub-frame Z per (azimuth_index, marker_id): (n,) arrays.

    z_mm: mean after k-sigma rejection; z_std_mm: scatter of the kept samples (0 for a
    single one); z_se_mm: the mean's standard error (:class:`~flapscope.rotor.stats.ClippedMean`
    ``se``, which accounts for the rejection); z_se_prop_mm: the standard error
    propagated from the points' covariances, or None without them; r_mm: mean distance
    from the axis of the kept samples; xy_mm (n, 2): their mean hub X, Y. errors: the
    heights' error (:mod:`flapscope.uncertainty`): the reference's scatter over its
    revolutions (type A, columns its revolutions) and, with a calibration covariance, the
    calibration's along hub Z (type B); axis_factor (3, P'): how the hub frame's Z axis
    turns (hub coordinates) for a one-sigma move of the calibration along each direction,
    or None. A flap is a measurement's height minus these: :func:`compute_flap` subtracts
    the errors too, and what the two share cancels.
    """

    azimuth_index: NDArray[np.int64]
    marker_id: NDArray[np.int64]
    z_mm: NDArray[np.float64]
    z_std_mm: NDArray[np.float64]
    z_se_mm: NDArray[np.float64]
    z_se_prop_mm: NDArray[np.float64] | None
    r_mm: NDArray[np.float64]
    n_used: NDArray[np.int64]
    n_rejected: NDArray[np.int64]
    xy_mm: NDArray[np.float64] | None = None
    errors: Errors | None = None
    axis_factor: NDArray[np.float64] | None = None

    def index(self) -> dict[tuple[int, int], int]:
        """Row number by (azimuth_index, marker_id)."""
        return {
            (int(a), int(m)): i
            for i, (a, m) in enumerate(zip(self.azimuth_index, self.marker_id, strict=True))
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "azimuth_index": int_list(self.azimuth_index),
            "marker_id": int_list(self.marker_id),
            "z_mm": float_list(self.z_mm),
            "z_std_mm": float_list(self.z_std_mm),
            "z_se_mm": float_list(self.z_se_mm),
            "z_se_prop_mm": None if self.z_se_prop_mm is None else float_list(self.z_se_prop_mm),
            "r_mm": float_list(self.r_mm),
            "n_used": int_list(self.n_used),
            "n_rejected": int_list(self.n_rejected),
            "xy_mm": None if self.xy_mm is None else float_list(self.xy_mm),
            "errors": None if self.errors is None else self.errors.to_dict(),
            "axis_factor": None if self.axis_factor is None else float_list(self.axis_factor),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReferenceHeights:
        """The heights :meth:`to_dict` wrote."""
        prop = data.get("z_se_prop_mm")
        xy, err, axis = data.get("xy_mm"), data.get("errors"), data.get("axis_factor")
        return cls(
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            marker_id=np.array(data["marker_id"], dtype=np.int64),
            z_mm=np.array(data["z_mm"], dtype=np.float64),
            z_std_mm=np.array(data["z_std_mm"], dtype=np.float64),
            z_se_mm=np.array(data["z_se_mm"], dtype=np.float64),
            z_se_prop_mm=None if prop is None else np.array(prop, dtype=np.float64),
            r_mm=np.array(data["r_mm"], dtype=np.float64),
            n_used=np.array(data["n_used"], dtype=np.int64),
            n_rejected=np.array(data["n_rejected"], dtype=np.int64),
            xy_mm=None if xy is None else np.array(xy, dtype=np.float64).reshape(-1, 2),
            errors=None if err is None else Errors.from_dict(err),
            axis_factor=None if axis is None else np.array(axis, dtype=np.float64).reshape(3, -1),
        )

    def flap_table(
        self,
        *,
        tip_radius_mm: float,
        azimuths_per_rev: int,
        azimuth0_deg: float = 0.0,
        hinge_offset_mm: float | None = None,
    ) -> FlapTable:
        """The reference session's own flap table: flap 0 by definition, with the heights' scatter.

        flap_std_mm is the heights' z_std_mm, flap_se_mm (flap_se_prop_mm) their standard
        error z_se_mm (z_se_prop_mm), and its errors the heights' scatter alone: how well the
        zero of flap is known (the calibration's error of an absolute height is no flap's).
        """
        err = None
        if self.errors is not None:
            err = Errors(self.errors.n, tuple(p for p in self.errors.parts if p.kind == "A"))
        return FlapTable(
            azimuth_index=self.azimuth_index.copy(),
            azimuth_deg=(azimuth0_deg + self.azimuth_index * (360.0 / azimuths_per_rev)).astype(np.float64),
            marker_id=self.marker_id.copy(),
            r_mm=self.r_mm.copy(),
            r_over_R=self.r_mm / tip_radius_mm,
            flap_mm=np.zeros(self.azimuth_index.size),
            flap_std_mm=self.z_std_mm.copy(),
            n_used=self.n_used.copy(),
            n_rejected=self.n_rejected.copy(),
            flap_se_mm=self.z_se_mm.copy(),
            flap_se_prop_mm=None if self.z_se_prop_mm is None else self.z_se_prop_mm.copy(),
            tip_radius_mm=float(tip_radius_mm),
            errors=err,
            hinge_offset_mm=hinge_offset_mm,
        )


def _inflation(c: ClippedMean) -> float:
    """The clipped mean's standard error over the plain mean's (1 when nothing could be clipped)."""
    return c.se * np.sqrt(c.n_used) / c.std if c.std > 0.0 else 1.0


def _calibration_ok(jac_hub: NDArray[np.float64] | None, calib_name: str | None, k: int) -> bool:
    if jac_hub is None or calib_name is None:
        return False
    if jac_hub.ndim != 3 or jac_hub.shape[:2] != (k, 3):
        raise ValueError(f"jac_hub: expected shape ({k}, 3, P'), got {jac_hub.shape}")
    return True


def reference_heights(
    reference_hub: PointTable,
    *,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
    jac_hub: NDArray[np.float64] | None = None,
    calib_name: str | None = None,
    axis_factor: NDArray[np.float64] | None = None,
) -> ReferenceHeights:
    """The reference session's Z (hub frame, mm) per azimuth and marker, k-sigma clipped.

    reference_hub: the reference session's points in the HUB frame. ``k_sigma`` and
    ``max_iter`` as :func:`~flapscope.rotor.stats.sigma_clip` (``max_iter=1``, the
    default: the paper's single pass; None: to convergence, which inflates the mean's
    variance, see :mod:`flapscope.rotor.stats`). ``jac_hub`` (K, 3, P'), ``calib_name`` and
    ``axis_factor`` (3, P'): each point's and the hub axis's one-sigma calibration moves in
    hub coordinates (see :class:`ReferenceHeights`), for the type B part of the errors.
    """
    if len(reference_hub) == 0:
        raise FitError("too_few_points", "the reference session has no points")
    az, mid, rows = _groups(reference_hub)
    n = az.size
    z = np.empty(n)
    std = np.empty(n)
    se = np.empty(n)
    se_prop = np.empty(n) if reference_hub.cov_mm2 is not None else None
    r = np.empty(n)
    used_n = np.empty(n, dtype=np.int64)
    rej_n = np.empty(n, dtype=np.int64)
    zz = reference_hub.xyz_mm[:, 2]
    rr = _radius(reference_hub.xyz_mm)
    xy = np.empty((n, 2))
    revs = np.unique(reference_hub.revolution)
    col = np.searchsorted(revs, reference_hub.revolution)
    with_b = _calibration_ok(jac_hub, calib_name, len(reference_hub))
    b_rows = np.zeros((n, jac_hub.shape[2] if with_b and jac_hub is not None else 0))
    cols, vals, infl = [], [], []
    for g, idx in enumerate(rows):
        c = sigma_clip(zz[idx], k_sigma=k_sigma, max_iter=max_iter)
        kept = idx[c.used]
        z[g], std[g], se[g], used_n[g], rej_n[g] = c.mean, c.std, c.se, c.n_used, c.n_rejected
        r[g] = float(rr[kept].mean())
        xy[g] = reference_hub.xyz_mm[kept, :2].mean(axis=0)
        if se_prop is not None and reference_hub.cov_mm2 is not None:
            se_prop[g] = float(np.sqrt(reference_hub.cov_mm2[kept, 2, 2].sum())) / c.n_used * _inflation(c)
        cols.append(col[kept])
        vals.append(zz[kept])
        infl.append(_inflation(c))
        if with_b and jac_hub is not None:
            b_rows[g] = jac_hub[kept, 2, :].mean(axis=0)
    factor, dof, unknown = scatter_factor(cols, vals, revs.size, inflation=infl, groups=mid)
    parts = [Part(f"{REFERENCE}:" + digest(z, az, mid), "A", REFERENCE, factor, dof, unknown)]
    if with_b and calib_name is not None:
        parts.append(Part.type_b(calib_name, b_rows))
    return ReferenceHeights(
        az,
        mid,
        z,
        std,
        se,
        se_prop,
        r,
        used_n,
        rej_n,
        xy_mm=xy,
        errors=Errors(n, tuple(parts)),
        axis_factor=None if not with_b or axis_factor is None else np.asarray(axis_factor, dtype=np.float64),
    )


@dataclass(frozen=True)
class FlapSamples:
    """Every revolution's flap sample, for the time-law and bootstrap fits: (K,) arrays.

    used: False for samples dropped by the k-sigma rejection of their (azimuth, marker).
    r_mm: the sample's own distance from the axis.
    """

    revolution: NDArray[np.int64]
    azimuth_index: NDArray[np.int64]
    marker_id: NDArray[np.int64]
    r_mm: NDArray[np.float64]
    flap_mm: NDArray[np.float64]
    used: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.revolution.size)

    def select(self, mask: NDArray[np.bool_]) -> FlapSamples:
        """The samples where the (K,) bool ``mask`` is true."""
        return FlapSamples(
            self.revolution[mask],
            self.azimuth_index[mask],
            self.marker_id[mask],
            self.r_mm[mask],
            self.flap_mm[mask],
            self.used[mask],
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "revolution": int_list(self.revolution),
            "azimuth_index": int_list(self.azimuth_index),
            "marker_id": int_list(self.marker_id),
            "r_mm": float_list(self.r_mm),
            "flap_mm": float_list(self.flap_mm),
            "used": [bool(u) for u in self.used],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FlapSamples:
        """The samples :meth:`to_dict` wrote."""
        return cls(
            revolution=np.array(data["revolution"], dtype=np.int64),
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            marker_id=np.array(data["marker_id"], dtype=np.int64),
            r_mm=np.array(data["r_mm"], dtype=np.float64),
            flap_mm=np.array(data["flap_mm"], dtype=np.float64),
            used=np.array(data["used"], dtype=np.bool_),
        )


@dataclass(frozen=True)
class FlapResult:
    """A session's flap: the table, the per-sample flaps, and what had no reference.

    missing_reference: (azimuth_index, marker_id) keys measured but absent from the
    reference (their samples are left out of the table and the samples).
    """

    table: FlapTable
    samples: FlapSamples
    missing_reference: tuple[tuple[int, int], ...]

    def of_markers(self, marker_ids: Sequence[int]) -> FlapResult:
        """The part of the result of ``marker_ids`` (one blade's markers)."""
        ids = [int(m) for m in marker_ids]
        keep = set(ids)
        return FlapResult(
            self.table.select(np.isin(self.table.marker_id, ids)),
            self.samples.select(np.isin(self.samples.marker_id, ids)),
            tuple(k for k in self.missing_reference if k[1] in keep),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "table": self.table.to_dict(),
            "samples": self.samples.to_dict(),
            "missing_reference": [list(k) for k in self.missing_reference],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FlapResult:
        """The result :meth:`to_dict` wrote."""
        return cls(
            table=FlapTable.from_dict(data["table"]),
            samples=FlapSamples.from_dict(data["samples"]),
            missing_reference=tuple((int(a), int(m)) for a, m in data["missing_reference"]),
        )


def compute_flap(
    measurement_hub: PointTable,
    reference: ReferenceHeights,
    *,
    tip_radius_mm: float,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
    jac_hub: NDArray[np.float64] | None = None,
    calib_name: str | None = None,
    hinge_offset_mm: float | None = None,
) -> FlapResult:
    """A measurement session's flap table and samples from its HUB-frame points.

    Per (azimuth_index, marker_id): samples h = z' - z_ref (z_ref from ``reference``),
    k-sigma rejection around their mean (iterated as ``max_iter`` says), then mean,
    scatter, counts, mean radius and its ratio to ``tip_radius_mm``. Raises FitError
    ``no_reference`` when no measured key has a reference height. ``hinge_offset_mm`` goes
    with the table (the paper's flap angle needs it).

    The table's errors (:mod:`flapscope.uncertainty`): the session's scatter over its
    revolutions (type A, one column a revolution, dof n_used - 1, unknown for one), minus
    the reference heights' errors; with ``jac_hub`` (K, 3, P', each point's one-sigma
    calibration moves in hub coordinates) and a reference that has them under the same
    ``calib_name``, the calibration's part through the flap's definition: the mean move of
    the kept points along Z, plus the hub axis's turn (the reference's ``axis_factor``)
    times the points' offset from the reference's, minus the reference's mean move. A
    calibration error that moves a rotor's points alike cancels there, as it does in flap.
    """
    if tip_radius_mm <= 0.0 or azimuths_per_rev < 1:
        raise ValueError("tip_radius_mm must be positive and azimuths_per_rev >= 1")
    ref_index = reference.index()
    az, mid, rows = _groups(measurement_hub)
    zz = measurement_hub.xyz_mm[:, 2]
    rr = _radius(measurement_hub.xyz_mm)
    cov = measurement_hub.cov_mm2
    ref_b = None if reference.errors is None else reference.errors.part(calib_name or "")
    with_b = _calibration_ok(jac_hub, calib_name, len(measurement_hub)) and ref_b is not None
    cols: list[NDArray[np.int64]] = []
    vals: list[NDArray[np.float64]] = []
    infl: list[float] = []
    b_rows: list[NDArray[np.float64]] = []
    ref_rows: list[int] = []
    out: dict[str, list[float]] = {
        k: [] for k in ("az", "mid", "r", "flap", "std", "used", "rej", "se", "sep")
    }
    sample_rows: list[NDArray[np.intp]] = []
    sample_flap: list[NDArray[np.float64]] = []
    sample_used: list[NDArray[np.bool_]] = []
    missing: list[tuple[int, int]] = []
    for g, idx in enumerate(rows):
        key = (int(az[g]), int(mid[g]))
        j = ref_index.get(key)
        if j is None:
            missing.append(key)
            continue
        h = zz[idx] - reference.z_mm[j]
        c = sigma_clip(h, k_sigma=k_sigma, max_iter=max_iter)
        kept = idx[c.used]
        out["az"].append(key[0])
        out["mid"].append(key[1])
        out["r"].append(float(rr[kept].mean()))
        out["flap"].append(c.mean)
        out["std"].append(c.std)
        out["used"].append(c.n_used)
        out["rej"].append(c.n_rejected)
        out["se"].append(float(np.hypot(c.se, reference.z_se_mm[j])))
        if cov is not None and reference.z_se_prop_mm is not None:
            # The plain mean's propagated variance, inflated as the scatter's for the rejection.
            se_mean = float(np.sqrt(cov[kept, 2, 2].sum())) / c.n_used * _inflation(c)
            out["sep"].append(float(np.hypot(se_mean, reference.z_se_prop_mm[j])))
        cols.append(measurement_hub.revolution[kept])
        vals.append(h[c.used])
        infl.append(_inflation(c))
        ref_rows.append(j)
        if with_b and jac_hub is not None:
            row = jac_hub[kept, 2, :].mean(axis=0)
            if reference.axis_factor is not None and reference.xy_mm is not None:
                offset = np.array([*(measurement_hub.xyz_mm[kept, :2].mean(axis=0) - reference.xy_mm[j]),
                                   c.mean])  # fmt: skip
                row = row + offset @ reference.axis_factor
            b_rows.append(row)
        sample_rows.append(idx)
        sample_flap.append(h)
        sample_used.append(c.used)
    if not out["az"]:
        raise FitError("no_reference", "no measured azimuth and marker has a reference height")
    az_i = np.array(out["az"], dtype=np.int64)
    r_mm = np.array(out["r"])
    flap_mm = np.array(out["flap"])
    # One scatter column per revolution of the samples (FlapSamples's): the time laws' part
    # of the same revolutions uses the same columns.
    revs = np.unique(np.concatenate([measurement_hub.revolution[r] for r in sample_rows]))
    cols = [np.searchsorted(revs, c) for c in cols]
    factor, dof, unknown = scatter_factor(cols, vals, revs.size, inflation=infl, groups=np.array(out["mid"]))
    parts = [
        Part(f"{SCATTER}:" + digest(flap_mm, az_i, np.array(out["mid"])), "A", SCATTER, factor, dof, unknown)
    ]
    if with_b and calib_name is not None:
        parts.append(Part.type_b(calib_name, np.array(b_rows)))
    errors = Errors(az_i.size, tuple(parts))
    if reference.errors is not None:
        ref_err = reference.errors.select(np.array(ref_rows, dtype=np.int64))
        if not with_b:
            ref_err = Errors(ref_err.n, tuple(p for p in ref_err.parts if p.kind == "A"))
        errors = errors.add(ref_err, sign=-1.0)
    table = FlapTable(
        azimuth_index=az_i,
        azimuth_deg=(azimuth0_deg + az_i * (360.0 / azimuths_per_rev)).astype(np.float64),
        marker_id=np.array(out["mid"], dtype=np.int64),
        r_mm=r_mm,
        r_over_R=r_mm / tip_radius_mm,
        flap_mm=flap_mm,
        flap_std_mm=np.array(out["std"]),
        n_used=np.array(out["used"], dtype=np.int64),
        n_rejected=np.array(out["rej"], dtype=np.int64),
        flap_se_mm=np.array(out["se"]),
        flap_se_prop_mm=np.array(out["sep"]) if len(out["sep"]) == az_i.size else None,
        tip_radius_mm=float(tip_radius_mm),
        errors=errors,
        hinge_offset_mm=hinge_offset_mm,
    )
    all_rows = np.concatenate(sample_rows)
    order = np.lexsort((measurement_hub.marker_id[all_rows], measurement_hub.azimuth_index[all_rows],
                        measurement_hub.revolution[all_rows]))  # fmt: skip
    sel = all_rows[order]
    samples = FlapSamples(
        revolution=measurement_hub.revolution[sel],
        azimuth_index=measurement_hub.azimuth_index[sel],
        marker_id=measurement_hub.marker_id[sel],
        r_mm=rr[sel],
        flap_mm=np.concatenate(sample_flap)[order],
        used=np.concatenate(sample_used)[order],
    )
    return FlapResult(table=table, samples=samples, missing_reference=tuple(missing))


def flap_from_rig(
    hub: HubFrame,
    reference_rig: PointTable,
    measurement_rig: PointTable,
    *,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
) -> FlapResult:
    """:func:`compute_flap` for RIG-frame reference and measurement points, through ``hub``.

    Tip radius, azimuths a revolution and azimuth 0 come from the hub frame (the campaign's).
    """
    ref = reference_heights(hub.points_to_hub(reference_rig), k_sigma=k_sigma, max_iter=max_iter)
    return compute_flap(
        hub.points_to_hub(measurement_rig),
        ref,
        tip_radius_mm=hub.tip_radius_mm,
        azimuths_per_rev=hub.azimuths_per_rev,
        azimuth0_deg=hub.azimuth0_deg,
        k_sigma=k_sigma,
        max_iter=max_iter,
        hinge_offset_mm=hub.hinge_offset_mm,
    )
