"""The hub frame from the reference session: shaft axis, origin and a proper rotation.

METHOD.md step 5 and formats.md (Conventions): Z on the shaft axis, positive up (towards
the side the blades flap to under thrust); X from the shaft towards the marked blade at
azimuth 0; Y completing a right-handed frame; the origin on the axis at the height of the
flat reference blade extrapolated to the flap hinge radius.

Which way is up is not assumed from where the cameras stand (below looking up, above
looking down, to one side): campaign.json's ``rotation`` is the sense of rotation seen
from +Z, so the sense in which the blade is seen to turn with increasing azimuth index in
the reference session fixes the sign of Z.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor._util import float_list, unit, wrap_deg
from flapscope.rotor.axis import (
    AxisEstimate,
    combine_axes_kmeans,
    fit_axis_joint,
    marker_residuals,
    mean_axis,
)
from flapscope.rotor.circle import MarkerAxis, fit_marker_axis
from flapscope.rotor.errors import FitError
from flapscope.rotor.points import PointTable

RotationSense = Literal["ccw", "cw"]
AxisMethod = Literal["joint", "kmeans"]
HUB_FRAME_FORMAT = "flapscope.hub-frame/1"


def rotation_sign(rotation: str) -> int:
    """+1 for ``ccw`` (psi increases counter-clockwise about +Z seen from +Z), -1 for ``cw``."""
    if rotation == "ccw":
        return 1
    if rotation == "cw":
        return -1
    raise ValueError(f"rotation must be 'ccw' or 'cw', got {rotation!r}")


def rotate_about(v: ArrayLike, axis: ArrayLike, angle_deg: float) -> NDArray[np.float64]:
    """``v`` (3,) rotated by ``angle_deg`` about the unit ``axis`` (right-hand rule; Rodrigues)."""
    k = unit(axis)
    x = np.asarray(v, dtype=np.float64)
    t = np.radians(angle_deg)
    return np.asarray(
        x * np.cos(t) + np.cross(k, x) * np.sin(t) + k * float(k @ x) * (1.0 - np.cos(t)), dtype=np.float64
    )


def frame_from_axis(axis: ArrayLike, x_hint: ArrayLike) -> NDArray[np.float64]:
    """The proper rotation R_hub_from_rig (3, 3) with rows X, Y, Z: Z = axis, X = x_hint made normal to it.

    Gram-Schmidt: X is ``x_hint`` minus its component along Z, normalised; Y = Z x X.
    det R = +1 by construction. Raises FitError ``degenerate`` when ``x_hint`` is
    (nearly) parallel to the axis.
    """
    z = unit(axis)
    h = np.asarray(x_hint, dtype=np.float64)
    xr = h - float(h @ z) * z
    if float(np.linalg.norm(xr)) <= 1e-9 * max(float(np.linalg.norm(h)), 1e-300):
        raise FitError("degenerate", "the X direction is parallel to the axis")
    x = unit(xr)
    y = np.cross(z, x)
    return np.vstack([x, y, z])


@dataclass(frozen=True)
class HubFrame(FixedColumns):
    """The hub frame in the rig frame, and how well the reference session defined it.

    R_hub_from_rig (3, 3): rows are the hub X, Y, Z axes in rig coordinates (det +1).
    origin_rig_mm (3,): the hub origin in the rig frame, mm. axis_rig (3,): hub Z in the
    rig frame (= the last row of R). residuals: per marker id, RMS 3D distance (mm) of
    its reference positions from its circle about the fitted axis. rejected: marker id to
    the reason it was left out of the axis fit. rotation: the campaign's sense;
    rotation_observed: the sense the blade was seen to turn with increasing azimuth index
    (``"unknown"`` with fewer than two azimuths). azimuth_residual_deg: per azimuth index,
    the blade's observed polar angle minus its nominal one (psi for ccw, -psi for cw),
    wrapped to [-180, 180). warnings: what a person should look at (e.g. a rotation
    mismatch). axis_kmeans_rig and axis_kmeans_angle_deg: the paper's K-means axis and
    its angle to the chosen axis, for comparison. Its JSON is hub_frame.json; its table
    (hub_residuals.csv) one row per reference marker: its residual, or why it was left out.
    """

    KIND: ClassVar[str] = "hub_residuals"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("marker_id", "", "a marker of the reference session"),
        Column(
            "rms_mm",
            "mm",
            "RMS 3D distance of its reference positions from its circle about the fitted axis; empty when "
            "it was left out of the fit",
        ),
        Column("used", "", "true when the marker is in the axis fit"),
        Column("reason", "", "why it was left out of the fit; empty when used"),
    )

    R_hub_from_rig: NDArray[np.float64]
    origin_rig_mm: NDArray[np.float64]
    axis_rig: NDArray[np.float64]
    method: str
    residuals: Mapping[int, float]
    rotation: str
    azimuths_per_rev: int
    azimuth0_deg: float
    tip_radius_mm: float
    hinge_offset_mm: float
    rejected: Mapping[int, str] = field(default_factory=dict)
    rotation_observed: str = "unknown"
    azimuth_residual_deg: Mapping[int, float] = field(default_factory=dict)
    origin_scatter_mm: float = 0.0
    axis_kmeans_rig: NDArray[np.float64] | None = None
    axis_kmeans_angle_deg: float | None = None
    warnings: tuple[str, ...] = ()
    up_from: str = "rotation"

    def __post_init__(self) -> None:
        r = np.asarray(self.R_hub_from_rig, dtype=np.float64)
        if r.shape != (3, 3):
            raise ValueError(f"HubFrame.R_hub_from_rig: expected shape (3, 3), got {r.shape}")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0.0:
            raise ValueError("HubFrame.R_hub_from_rig: not a proper rotation (orthonormal, det +1)")
        o = np.asarray(self.origin_rig_mm, dtype=np.float64).reshape(3)
        object.__setattr__(self, "R_hub_from_rig", r)
        object.__setattr__(self, "origin_rig_mm", o)
        object.__setattr__(self, "axis_rig", np.asarray(self.axis_rig, dtype=np.float64).reshape(3))

    def to_hub(self, xyz_rig_mm: ArrayLike) -> NDArray[np.float64]:
        """(K, 3) rig-frame points (mm) in the hub frame (mm)."""
        p = np.asarray(xyz_rig_mm, dtype=np.float64).reshape(-1, 3)
        return np.asarray((p - self.origin_rig_mm) @ self.R_hub_from_rig.T, dtype=np.float64)

    def to_rig(self, xyz_hub_mm: ArrayLike) -> NDArray[np.float64]:
        """(K, 3) hub-frame points (mm) in the rig frame (mm)."""
        p = np.asarray(xyz_hub_mm, dtype=np.float64).reshape(-1, 3)
        return np.asarray(p @ self.R_hub_from_rig + self.origin_rig_mm, dtype=np.float64)

    def points_to_hub(self, points_rig: PointTable) -> PointTable:
        """A rig-frame point table in the hub frame, covariances rotated (R C R^T)."""
        cov = None
        if points_rig.cov_mm2 is not None:
            r = self.R_hub_from_rig
            cov = np.einsum("ij,kjl,ml->kim", r, points_rig.cov_mm2, r)
        return points_rig.with_xyz(self.to_hub(points_rig.xyz_mm), cov)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": HUB_FRAME_FORMAT,
            "R_hub_from_rig": float_list(self.R_hub_from_rig),
            "origin_rig_mm": float_list(self.origin_rig_mm),
            "axis_rig": float_list(self.axis_rig),
            "method": self.method,
            "residuals": [
                {"marker_id": int(m), "rms_mm": float(v)} for m, v in sorted(self.residuals.items())
            ],
            "rejected": [{"marker_id": int(m), "reason": v} for m, v in sorted(self.rejected.items())],
            "rotation": self.rotation,
            "rotation_observed": self.rotation_observed,
            "azimuths_per_rev": self.azimuths_per_rev,
            "azimuth0_deg": self.azimuth0_deg,
            "tip_radius_mm": self.tip_radius_mm,
            "hinge_offset_mm": self.hinge_offset_mm,
            "azimuth_residual_deg": [
                {"azimuth_index": int(i), "residual_deg": float(v)}
                for i, v in sorted(self.azimuth_residual_deg.items())
            ],
            "origin_scatter_mm": self.origin_scatter_mm,
            "axis_kmeans_rig": None if self.axis_kmeans_rig is None else float_list(self.axis_kmeans_rig),
            "axis_kmeans_angle_deg": self.axis_kmeans_angle_deg,
            "warnings": list(self.warnings),
            "up_from": self.up_from,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HubFrame:
        """The inverse of :meth:`to_dict`; raises ValueError on a missing or malformed field."""
        try:
            km = data.get("axis_kmeans_rig")
            return cls(
                R_hub_from_rig=np.array(data["R_hub_from_rig"], dtype=np.float64),
                origin_rig_mm=np.array(data["origin_rig_mm"], dtype=np.float64),
                axis_rig=np.array(data["axis_rig"], dtype=np.float64),
                method=str(data["method"]),
                residuals={int(r["marker_id"]): float(r["rms_mm"]) for r in data["residuals"]},
                rejected={int(r["marker_id"]): str(r["reason"]) for r in data.get("rejected", [])},
                rotation=str(data["rotation"]),
                rotation_observed=str(data.get("rotation_observed", "unknown")),
                azimuths_per_rev=int(data["azimuths_per_rev"]),
                azimuth0_deg=float(data["azimuth0_deg"]),
                tip_radius_mm=float(data["tip_radius_mm"]),
                hinge_offset_mm=float(data["hinge_offset_mm"]),
                azimuth_residual_deg={
                    int(r["azimuth_index"]): float(r["residual_deg"])
                    for r in data.get("azimuth_residual_deg", [])
                },
                origin_scatter_mm=float(data.get("origin_scatter_mm", 0.0)),
                axis_kmeans_rig=None if km is None else np.array(km, dtype=np.float64),
                axis_kmeans_angle_deg=(
                    None
                    if data.get("axis_kmeans_angle_deg") is None
                    else float(data["axis_kmeans_angle_deg"])
                ),
                warnings=tuple(str(w) for w in data.get("warnings", [])),
                up_from=str(data.get("up_from", "rotation")),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"HubFrame.from_dict: missing or malformed field: {exc}") from exc

    def rows(self) -> list[Row]:
        """hub_residuals.csv: one row per marker of the fit or left out of it, by marker id."""
        ids = sorted({int(m) for m in self.residuals} | {int(m) for m in self.rejected})
        return [
            {
                "marker_id": m,
                "rms_mm": float(self.residuals[m]) if m in self.residuals else None,
                "used": m in self.residuals,
                "reason": self.rejected.get(m),
            }
            for m in ids
        ]


def origin_height(
    points: PointTable,
    axis: AxisEstimate,
    *,
    tip_radius_mm: float,
    hinge_offset_mm: float,
    order: int = 2,
    blade_of: Mapping[int, int] | None = None,
) -> tuple[float, float]:
    """The paper's origin height along the axis: (mean, std over azimuths), mm from ``axis.point_mm``.

    At each azimuth index, a polynomial of ``order`` in r/R is fitted by least squares to
    the markers' mean axial coordinate Z against their mean r/R (each marker averaged over
    the revolutions), and evaluated at r_hinge/R; the values are averaged over azimuths
    (paper, section 1.2, Fig. 4). An azimuth with fewer than ``order + 2`` markers (one
    residual degree of freedom) is skipped; FitError ``too_few_points`` if all are.
    ``blade_of`` (marker id to blade, several marked blades): one polynomial per azimuth and
    blade, all of them averaged: the origin is every blade's, not one blade's; markers it does
    not name are left out (those off the pitch axis of a layout with chordwise markers).
    """
    n = unit(axis.direction)
    d = points.xyz_mm - axis.point_mm
    z = d @ n
    r = np.sqrt(np.maximum(np.sum(d**2, axis=1) - z**2, 0.0)) / tip_radius_mm
    x_h = hinge_offset_mm / tip_radius_mm
    values = []
    blade = (
        np.zeros(len(points), dtype=np.int64)
        if blade_of is None
        else np.array([blade_of.get(int(m), -1) for m in points.marker_id], dtype=np.int64)
    )
    for az, b in sorted({(int(a), int(bb)) for a, bb in zip(points.azimuth_index, blade, strict=True)}):
        if b < 0:
            continue  # a marker blade_of does not name (off the pitch axis): not the blade line's
        sel_az = (points.azimuth_index == az) & (blade == b)
        mids = np.unique(points.marker_id[sel_az])
        if mids.size < order + 2:
            continue
        zs = np.array([z[sel_az & (points.marker_id == m)].mean() for m in mids])
        rs = np.array([r[sel_az & (points.marker_id == m)].mean() for m in mids])
        vander = np.vander(rs, order + 1, increasing=True)
        coef, _, rank, _ = np.linalg.lstsq(vander, zs, rcond=None)
        if rank < order + 1:
            continue
        values.append(float(np.polynomial.polynomial.polyval(x_h, coef)))
    if not values:
        raise FitError(
            "too_few_points",
            f"no azimuth has the {order + 2} markers an order-{order} origin polynomial needs",
        )
    v = np.array(values)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def _blade_angles_deg(
    points: PointTable, origin: NDArray[np.float64], rot: NDArray[np.float64]
) -> dict[int, float]:
    """Per azimuth index, the polar angle (deg, about hub +Z from hub X) of the blade's summed radial vector."""
    hub = (points.xyz_mm - origin) @ rot.T
    out: dict[int, float] = {}
    for az in points.azimuth_indices():
        sel = points.azimuth_index == az
        sx, sy = float(hub[sel, 0].sum()), float(hub[sel, 1].sum())
        if sx != 0.0 or sy != 0.0:
            out[az] = float(np.degrees(np.arctan2(sy, sx)))
    return out


def _observed_sense(angles: Mapping[int, float], azimuths_per_rev: int) -> str:
    """``ccw``/``cw`` from the sign of the blade's angle steps between azimuth indices < 180 deg apart."""
    idx = sorted(angles)
    step = 360.0 / azimuths_per_rev
    steps = [
        float(wrap_deg(angles[b] - angles[a])) for a, b in itertools.pairwise(idx) if (b - a) * step < 180.0
    ]
    total = float(np.sum(steps)) if steps else 0.0
    if total == 0.0:
        return "unknown"
    return "ccw" if total > 0.0 else "cw"


def build_hub_frame(
    reference_rig: PointTable,
    *,
    tip_radius_mm: float,
    hinge_offset_mm: float,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    rotation: RotationSense = "ccw",
    method: AxisMethod = "joint",
    blade_marker_ids: Sequence[int] | None = None,
    origin_order: int = 2,
    x_from: Literal["azimuth0", "all"] = "azimuth0",
    up_rig: ArrayLike | None = None,
    n_clusters: int = 2,
    seed: int = 0,
    reject_factor: float = 3.0,
    strict_rotation: bool = False,
    blade_of: Mapping[int, int] | None = None,
) -> HubFrame:
    """The hub frame from the reference session's points (rig frame, mm).

    1. Each marker's axis (:func:`~flapscope.rotor.circle.fit_marker_axis`); markers whose
       fit fails are left out, with the reason, in ``rejected``.
    2. The paper's K-means combination of those axes; with ``method="joint"`` (default)
       it initialises the joint robust fit of one axis to all markers
       (:func:`~flapscope.rotor.axis.fit_axis_joint`), which may reject more markers.
    3. Z points up: the sense in which the blade turns with increasing azimuth index, seen
       from +Z, is the campaign's ``rotation`` (FitError ``rotation_unknown`` when the
       reference's azimuths cannot show it); or, if ``up_rig`` is given, Z has a positive
       dot with it (and the observed sense is only checked).
    4. Origin: :func:`origin_height` on the blade's markers, put on the axis.
    5. X towards the blade at psi = 0: with ``x_from="azimuth0"`` the blade's summed
       radial vector at azimuth index 0 (which is at psi = ``azimuth0_deg``), turned back
       by azimuth0_deg against the rotation; with ``"all"`` the circular mean over all
       azimuth indices of the blade's angle minus its nominal psi.
    6. The observed sense of rotation is compared with ``rotation``; a mismatch is a
       warning in the result (or FitError ``rotation_mismatch`` if ``strict_rotation``).

    blade_marker_ids: the marked blade's markers (default: all markers), used for the
    origin and X; the axis uses every marker. ``blade_of`` (marker id to blade, a campaign
    with several marked blades): the origin from every blade (:func:`origin_height`); X and
    the sense of rotation stay blade_marker_ids' (blade 0's). Raises FitError when the reference
    session cannot define a frame (too few markers or positions, degenerate data).
    """
    if azimuths_per_rev < 1:
        raise ValueError(f"azimuths_per_rev must be >= 1, got {azimuths_per_rev}")
    sign = rotation_sign(rotation)
    # Marker axes only need one shared orientation until the sign is decided below: the
    # normal of the plane through all reference points serves (its sign is arbitrary).
    up = unit(up_rig) if up_rig is not None else _plane_normal(reference_rig.xyz_mm)
    rejected: dict[int, str] = {}
    clustered_out: list[int] = []
    axes: list[MarkerAxis] = []
    for mid in reference_rig.marker_ids():
        try:
            axes.append(
                fit_marker_axis(reference_rig.xyz_mm[reference_rig.marker_id == mid], marker_id=mid, up=up)
            )
        except FitError as exc:
            rejected[mid] = str(exc)
    if not axes:
        raise FitError("too_few_points", f"no marker gives an axis: {rejected or 'no points'}")
    kmeans_axis = combine_axes_kmeans(axes, n_clusters=n_clusters, seed=seed)
    good = reference_rig.select(np.isin(reference_rig.marker_id, [a.marker_id for a in axes]))
    if method == "joint":
        try:
            init = kmeans_axis
            joint = fit_axis_joint(good, init=init, reject_factor=reject_factor)
        except FitError:
            joint = fit_axis_joint(good, init=mean_axis(axes), reject_factor=reject_factor)
        axis = joint.axis
        rejected.update(dict(joint.rejected))
    elif method == "kmeans":
        axis = kmeans_axis
        clustered_out = [a.marker_id for a in axes if a.marker_id not in axis.marker_ids]
    else:
        raise ValueError(f"method must be 'joint' or 'kmeans', got {method!r}")
    direction = axis.direction if float(axis.direction @ up) > 0.0 else -axis.direction
    used = good.select(np.isin(good.marker_id, axis.marker_ids))
    blade = used if blade_marker_ids is None else used.select(np.isin(used.marker_id, list(blade_marker_ids)))
    if len(blade) == 0:
        raise FitError("too_few_points", "none of the blade's markers survived the axis fit")
    if up_rig is None:
        seen = _observed_sense(
            _blade_angles_deg(blade, axis.point_mm, frame_from_axis(direction, _any_normal(direction))),
            azimuths_per_rev,
        )
        if seen == "unknown":
            raise FitError(
                "rotation_unknown",
                "the reference session does not show which way the blade turns (it needs frames at two "
                "azimuth indices less than 180 deg apart), so which side of the rotor is up cannot be told",
            )
        if seen != rotation:
            direction = -direction
        up = direction
    axis = AxisEstimate(direction, axis.point_mm, axis.marker_ids, axis.method)
    z0, z_scatter = origin_height(
        blade if blade_of is None else used,
        axis,
        tip_radius_mm=tip_radius_mm,
        hinge_offset_mm=hinge_offset_mm,
        order=origin_order,
        blade_of=blade_of,
    )
    origin = axis.point_mm + z0 * direction

    provisional = frame_from_axis(direction, _any_normal(direction))
    angles = _blade_angles_deg(blade, origin, provisional)
    step = 360.0 / azimuths_per_rev
    if x_from == "azimuth0":
        if 0 not in angles:
            raise FitError(
                "too_few_points", "no blade point at azimuth index 0 to define X (try x_from='all')"
            )
        theta_x = angles[0] - sign * azimuth0_deg
    elif x_from == "all":
        diffs = np.radians([angles[i] - sign * (azimuth0_deg + i * step) for i in angles])
        theta_x = float(np.degrees(np.arctan2(np.sin(diffs).mean(), np.cos(diffs).mean())))
    else:
        raise ValueError(f"x_from must be 'azimuth0' or 'all', got {x_from!r}")
    x_dir = rotate_about(provisional[0], direction, theta_x)
    rot = frame_from_axis(direction, x_dir)

    hub_angles = _blade_angles_deg(blade, origin, rot)
    observed = _observed_sense(hub_angles, azimuths_per_rev)
    az_res = {i: float(wrap_deg(a - sign * (azimuth0_deg + i * step))) for i, a in sorted(hub_angles.items())}
    warnings: list[str] = []
    if observed != "unknown" and observed != rotation:
        msg = (
            f"the blade turns {observed} with increasing azimuth index, but the campaign says {rotation}: "
            "check the campaign's rotation or the azimuth indexing"
        )
        if strict_rotation:
            raise FitError("rotation_mismatch", msg)
        warnings.append(msg)
    for mid, why in sorted(rejected.items()):
        warnings.append(f"marker {mid} left out of the axis fit: {why}")
    for mid in clustered_out:
        # The paper's combination averages only the largest cluster; the others are not errors.
        rejected[mid] = "outside the largest K-means cluster of marker axes"

    per = marker_residuals(used, direction, axis.point_mm)
    km_dir = kmeans_axis.direction if float(kmeans_axis.direction @ up) > 0.0 else -kmeans_axis.direction
    km_angle = float(np.degrees(np.arctan2(np.linalg.norm(np.cross(km_dir, direction)), km_dir @ direction)))
    return HubFrame(
        R_hub_from_rig=rot,
        origin_rig_mm=origin,
        axis_rig=rot[2].copy(),
        method=method,
        residuals={m: v[2] for m, v in per.items()},
        rotation=rotation,
        azimuths_per_rev=int(azimuths_per_rev),
        azimuth0_deg=float(azimuth0_deg),
        tip_radius_mm=float(tip_radius_mm),
        hinge_offset_mm=float(hinge_offset_mm),
        rejected=rejected,
        rotation_observed=observed,
        azimuth_residual_deg=az_res,
        origin_scatter_mm=z_scatter,
        axis_kmeans_rig=km_dir,
        axis_kmeans_angle_deg=km_angle,
        warnings=tuple(warnings),
        up_from="rotation" if up_rig is None else "up_rig",
    )


def _plane_normal(xyz_mm: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit normal (3,) of the least-squares plane through (N, 3) points, sign made deterministic."""
    p = np.asarray(xyz_mm, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] < 3:
        return np.array([0.0, 0.0, 1.0])
    _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
    n = np.asarray(vt[-1], dtype=np.float64)
    k = int(np.argmax(np.abs(n)))
    return n if n[k] > 0 else -n


def _any_normal(direction: NDArray[np.float64]) -> NDArray[np.float64]:
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    return np.asarray(np.cross(direction, np.cross(helper, direction)), dtype=np.float64)
