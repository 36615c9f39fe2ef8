"""Lead-lag per azimuth: the blade line's in-plane angle against its nominal azimuth.

Beyond the paper (METHOD.md, Beyond the paper): from the same hub-frame points as the
flap. For each frame (revolution, azimuth index) the blade line is the total-least-
squares line through the markers' hub XY, pointed outwards; its polar angle theta
(about +Z, from X) is compared with the nominal theta = +psi (ccw) or -psi (cw). The
lead-lag angle is positive in the direction of rotation (the blade leads).

Its uncertainty (:mod:`flapscope.uncertainty`): the scatter over revolutions (type A) and,
given each point's calibration sensitivity, the calibration's (type B) through the line
fit, both minus the reference's. A calibration error that turns the whole rotor in the
hub frame turns the reference alike and cancels.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor._util import float_list, int_list, wrap_deg
from flapscope.rotor.errors import FitError
from flapscope.rotor.hub import rotation_sign
from flapscope.rotor.points import PointTable
from flapscope.rotor.stats import sigma_clip
from flapscope.uncertainty import CALIBRATION, SCATTER, Errors, Part, digest, scatter_factor


@dataclass(frozen=True)
class LeadLagTable(FixedColumns):
    """Lead-lag per azimuth index, and per frame.

    azimuth_index, azimuth_deg, lag_deg (mean after k-sigma rejection over revolutions),
    lag_std_deg (scatter of the kept, 0 for one), n_used, n_rejected: (A,) arrays.
    sample_revolution, sample_azimuth_index, sample_lag_deg, sample_used: (F,) arrays,
    one per frame with enough markers. relative_to_reference: True when a reference
    session's per-azimuth mean was subtracted. errors: the angles' errors (None: none
    computed). Its table is leadlag.csv, one row per azimuth.
    """

    KIND: ClassVar[str] = "leadlag"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("azimuth_index", "", "the azimuth trigger's index i"),
        Column("azimuth_deg", "deg", "psi = azimuth0_deg + i * 360 / azimuths_per_rev"),
        Column(
            "lag_deg",
            "deg",
            "mean in-plane angle of the blade line against psi, positive in the direction of rotation "
            "(the blade leads), relative to the reference session's at the same azimuth",
        ),
        Column("lag_std_deg", "deg", "standard deviation (ddof 1) of the kept revolutions' angle; 0 for one"),
        Column("n_used", "", "revolutions kept by the 2-sigma rejection"),
        Column("n_rejected", "", "revolutions rejected by it"),
        Column(
            "lag_u95_deg",
            "deg",
            "lag_deg's expanded uncertainty at 95 %: its scatter over the revolutions and the reference's "
            "(type A) and the calibration's (type B); empty when unknown (one revolution)",
        ),
    )

    azimuth_index: NDArray[np.int64]
    azimuth_deg: NDArray[np.float64]
    lag_deg: NDArray[np.float64]
    lag_std_deg: NDArray[np.float64]
    n_used: NDArray[np.int64]
    n_rejected: NDArray[np.int64]
    sample_revolution: NDArray[np.int64]
    sample_azimuth_index: NDArray[np.int64]
    sample_lag_deg: NDArray[np.float64]
    sample_used: NDArray[np.bool_]
    relative_to_reference: bool
    errors: Errors | None = None

    def u95(self) -> NDArray[np.float64]:
        """(A,) each angle's expanded uncertainty at 95 % (NaN unknown or without errors)."""
        if self.errors is None:
            return np.full(self.lag_deg.size, np.nan)
        return self.errors.budget().u95

    def to_dict(self) -> dict[str, Any]:
        return {
            "azimuth_index": int_list(self.azimuth_index),
            "azimuth_deg": float_list(self.azimuth_deg),
            "lag_deg": float_list(self.lag_deg),
            "lag_std_deg": float_list(self.lag_std_deg),
            "n_used": int_list(self.n_used),
            "n_rejected": int_list(self.n_rejected),
            "samples": {
                "revolution": int_list(self.sample_revolution),
                "azimuth_index": int_list(self.sample_azimuth_index),
                "lag_deg": float_list(self.sample_lag_deg),
                "used": [bool(u) for u in self.sample_used],
            },
            "relative_to_reference": self.relative_to_reference,
            "lag_u95_deg": [None if not np.isfinite(v) else float(v) for v in self.u95()],
            "errors": None if self.errors is None else self.errors.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LeadLagTable:
        """The table :meth:`to_dict` wrote."""
        s = data["samples"]
        return cls(
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            azimuth_deg=np.array(data["azimuth_deg"], dtype=np.float64),
            lag_deg=np.array(data["lag_deg"], dtype=np.float64),
            lag_std_deg=np.array(data["lag_std_deg"], dtype=np.float64),
            n_used=np.array(data["n_used"], dtype=np.int64),
            n_rejected=np.array(data["n_rejected"], dtype=np.int64),
            sample_revolution=np.array(s["revolution"], dtype=np.int64),
            sample_azimuth_index=np.array(s["azimuth_index"], dtype=np.int64),
            sample_lag_deg=np.array(s["lag_deg"], dtype=np.float64),
            sample_used=np.array(s["used"], dtype=np.bool_),
            relative_to_reference=bool(data["relative_to_reference"]),
            errors=None if data.get("errors") is None else Errors.from_dict(data["errors"]),
        )

    @classmethod
    def empty(cls, *, relative_to_reference: bool = True) -> LeadLagTable:
        """A table with no azimuth (a session whose frames give no blade line)."""
        i, f = np.zeros(0, dtype=np.int64), np.zeros(0)
        return cls(i, f, f.copy(), f.copy(), i.copy(), i.copy(), i.copy(), i.copy(), f.copy(),
                   np.zeros(0, dtype=np.bool_), relative_to_reference)  # fmt: skip

    def rows(self) -> list[Row]:
        """leadlag.csv: one row per azimuth."""
        u95 = self.u95()
        return [
            {
                "azimuth_index": int(self.azimuth_index[i]),
                "azimuth_deg": float(self.azimuth_deg[i]),
                "lag_deg": float(self.lag_deg[i]),
                "lag_std_deg": float(self.lag_std_deg[i]),
                "n_used": int(self.n_used[i]),
                "n_rejected": int(self.n_rejected[i]),
                "lag_u95_deg": float(u95[i]) if np.isfinite(u95[i]) else None,
            }
            for i in range(self.azimuth_index.size)
        ]


def blade_line_sensitivity_deg(
    xy_mm: NDArray[np.float64], moves_xy: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(Q,) deg: how :func:`blade_line_angle_deg` turns when the (n, 2) points move by (n, 2, Q).

    First order: sum_j rho_j (nu . d_j) / sum_j rho_j^2, rho_j the points' positions along the
    line from their centroid and nu its normal (the line's direction turned +90 deg).
    """
    p = np.asarray(xy_mm, dtype=np.float64)
    centred = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    d = vt[0]
    if float(d @ p.mean(axis=0)) < 0.0:
        d = -d
    nu = np.array([-d[1], d[0]])
    rho = centred @ d
    den = float(rho @ rho)
    if den == 0.0:
        return np.zeros(moves_xy.shape[2])
    return np.asarray(np.degrees(np.einsum("j,i,jiq->q", rho, nu, moves_xy) / den), dtype=np.float64)


def blade_line_angle_deg(xy_mm: NDArray[np.float64]) -> float:
    """The polar angle (deg, about +Z from X) of the outward blade line through (n, 2) hub XY points.

    Total least squares: the principal direction of the centred points, pointed away
    from the axis (positive dot with their mean). Raises FitError ``degenerate`` for
    fewer than two distinct points.
    """
    p = np.asarray(xy_mm, dtype=np.float64)
    centred = p - p.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if p.shape[0] < 2 or s[0] == 0.0:
        raise FitError("degenerate", "a blade line needs at least two distinct marker positions")
    d = vt[0]
    if float(d @ p.mean(axis=0)) < 0.0:
        d = -d
    return float(np.degrees(np.arctan2(d[1], d[0])))


def lead_lag(
    points_hub: PointTable,
    *,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    rotation: str = "ccw",
    marker_ids: Sequence[int] | None = None,
    reference: LeadLagTable | None = None,
    min_markers: int = 2,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
    jac_hub: NDArray[np.float64] | None = None,
    calib_name: str | None = None,
) -> LeadLagTable:
    """Lead-lag angles (deg) per azimuth from HUB-frame points of one blade's markers.

    ``jac_hub`` (K, 3, P'), ``calib_name``: each point's one-sigma calibration moves in hub
    coordinates, for the calibration's part of the errors (with a reference that has it).

    marker_ids: the blade's markers (default: all). A frame with fewer than
    ``min_markers`` markers is skipped. With ``reference`` (the reference session's
    table), its per-azimuth mean is subtracted from every sample (azimuths missing from
    it are dropped), so the result is the change of lead-lag from the reference. Raises
    FitError ``too_few_points`` when no frame has enough markers.
    """
    sign = rotation_sign(rotation)
    keep_pts = (
        np.ones(len(points_hub), dtype=np.bool_)
        if marker_ids is None
        else np.isin(points_hub.marker_id, list(marker_ids))
    )
    pts = points_hub.select(keep_pts)
    jac = None if jac_hub is None or calib_name is None else jac_hub[keep_pts]
    if len(pts) == 0:
        raise FitError("too_few_points", "no points of the blade's markers")
    keys = np.column_stack([pts.revolution, pts.azimuth_index])
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    ref_mean: dict[int, float] = {}
    if reference is not None:
        ref_mean = {int(a): float(v) for a, v in zip(reference.azimuth_index, reference.lag_deg, strict=True)}
    revs: list[int] = []
    azs: list[int] = []
    lags: list[float] = []
    sens: list[NDArray[np.float64]] = []
    step = 360.0 / azimuths_per_rev
    for g in range(uniq.shape[0]):
        sel = inverse == g
        if int(sel.sum()) < max(min_markers, 2):
            continue
        rev, az = int(uniq[g, 0]), int(uniq[g, 1])
        if reference is not None and az not in ref_mean:
            continue
        theta = blade_line_angle_deg(pts.xyz_mm[sel, :2])
        if jac is not None:
            sens.append(sign * blade_line_sensitivity_deg(pts.xyz_mm[sel, :2], jac[sel, :2, :]))
        lag = float(wrap_deg(sign * theta - (azimuth0_deg + az * step)))
        if reference is not None:
            lag = float(wrap_deg(lag - ref_mean[az]))
        revs.append(rev)
        azs.append(az)
        lags.append(lag)
    if not lags:
        raise FitError("too_few_points", f"no frame has the {max(min_markers, 2)} markers a blade line needs")
    s_rev = np.array(revs, dtype=np.int64)
    s_az = np.array(azs, dtype=np.int64)
    s_lag = np.array(lags)
    s_used = np.zeros(s_lag.size, dtype=np.bool_)
    az_out = np.unique(s_az)
    mean, std, n_used, n_rej = [], [], [], []
    revs_all = np.unique(s_rev)
    cols, vals, infl, b_rows = [], [], [], []
    for a in az_out:
        idx = np.flatnonzero(s_az == a)
        c = sigma_clip(s_lag[idx], k_sigma=k_sigma, max_iter=max_iter)
        s_used[idx[c.used]] = True
        mean.append(c.mean)
        std.append(c.std)
        n_used.append(c.n_used)
        n_rej.append(c.n_rejected)
        kept = idx[c.used]
        cols.append(np.searchsorted(revs_all, s_rev[kept]))
        vals.append(s_lag[kept])
        infl.append(c.se * np.sqrt(c.n_used) / c.std if c.std > 0.0 else 1.0)
        if sens:
            b_rows.append(np.mean([sens[k] for k in kept], axis=0))
    factor, dof, unknown = scatter_factor(
        cols, vals, revs_all.size, inflation=infl, groups=np.zeros(az_out.size, dtype=np.int64)
    )
    parts = [Part.type_a(f"{SCATTER}:lag:" + digest(np.array(mean), az_out), factor, dof, unknown)]
    if b_rows and calib_name is not None:
        parts.append(Part.type_b(calib_name, np.array(b_rows), CALIBRATION))
    errors = Errors(az_out.size, tuple(parts))
    if reference is not None and reference.errors is not None:
        ref_idx = {int(a): i for i, a in enumerate(reference.azimuth_index)}
        ref_err = reference.errors.select(np.array([ref_idx[int(a)] for a in az_out], dtype=np.int64))
        if not b_rows:
            ref_err = Errors(ref_err.n, tuple(p for p in ref_err.parts if p.kind == "A"))
        errors = errors.add(ref_err, sign=-1.0)
    return LeadLagTable(
        azimuth_index=az_out.astype(np.int64),
        azimuth_deg=(azimuth0_deg + az_out * step).astype(np.float64),
        lag_deg=np.array(mean),
        lag_std_deg=np.array(std),
        n_used=np.array(n_used, dtype=np.int64),
        n_rejected=np.array(n_rej, dtype=np.int64),
        sample_revolution=s_rev,
        sample_azimuth_index=s_az,
        sample_lag_deg=s_lag,
        sample_used=s_used,
        relative_to_reference=reference is not None,
        errors=errors,
    )
