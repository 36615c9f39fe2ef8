"""Section pitch from chordwise markers: per frame and torsion station, in the hub frame.

Beyond the paper (METHOD.md, Beyond the paper; docs/results.md, torsion). A station's
markers (:mod:`flapscope.rotor.torsion_layout`) lie on one line across the chord of the
blade's surface. In one frame (revolution, azimuth index) their hub-frame points P_i at
layout chord positions c_i (mm, positive towards the leading edge) give, by least squares,
the line P(c) = P0 + c D: P0 is the section's point on the pitch axis (c = 0) and D the
chord direction (mm per mm of chord; |D| is 1 for a perfect measurement). The blade's local
frame there:

- u: the blade line's horizontal direction, the total-least-squares line through the
  frame's pitch-axis points (markers at chord 0 and every station's P0), outwards;
- beta: the local flap slope, atan(dz/dr) of a polynomial z(r) (degree up to 3) through
  those points and the flap hinge (r = hinge offset, z = 0), midway between the radii of the
  station's markers seen;
- m: horizontal, perpendicular to u, in the direction of rotation (towards the leading
  edge); e_s = cos(beta) u + sin(beta) Z along the span; n = Z made perpendicular to e_s.

The section's pitch is theta = atan2(D . n, D . m): the chord line's angle about the span
axis, nose (leading edge) up positive, with the flap slope removed (a chord line pitched by
theta on a blade flapped by beta has D . Z = sin(theta) cos(beta), so atan2(D . Z, D . m)
would read theta a factor cos(beta) short: 0.02 deg at 8 deg pitch and 4 deg of slope).
Markers at different radii put part of the span in D; n is perpendicular to the span, so
that part drops out, to first order in the slope's error times their radial distance.

Only two markers of a station need to be seen; a station seen with one marker in a frame
gives no pitch there (it is counted); its marker still has its own flap in flap.csv.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.rotor._util import float_list, int_list
from flapscope.rotor.hub import rotation_sign
from flapscope.rotor.points import PointTable
from flapscope.rotor.torsion_layout import TorsionStation

F64 = NDArray[np.float64]
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SectionSamples:
    """Every frame's sections: (K,) arrays, one entry per frame and station seen with two or
    more chord positions, sorted by revolution, azimuth index and station.

    theta_deg: section pitch; point_mm (K, 3): the pitch-axis point P0, hub frame;
    motion (K, 3): unit horizontal direction of rotation there (m); slope_deg: the local
    flap slope beta; chord_scale: |D| in the (m, n) plane (1 when the measured chord
    distances match the layout's); n_markers: markers seen. single: per station, how many
    frames saw only one of its chord positions (a missing partner).
    """

    revolution: NDArray[np.int64]
    azimuth_index: NDArray[np.int64]
    station: NDArray[np.int64]
    theta_deg: F64
    point_mm: F64
    motion: F64
    slope_deg: F64
    chord_scale: F64
    n_markers: NDArray[np.int64]
    single: dict[int, int]

    def __len__(self) -> int:
        return int(self.revolution.size)

    def select(self, mask: NDArray[np.bool_]) -> SectionSamples:
        return SectionSamples(
            self.revolution[mask],
            self.azimuth_index[mask],
            self.station[mask],
            self.theta_deg[mask],
            self.point_mm[mask],
            self.motion[mask],
            self.slope_deg[mask],
            self.chord_scale[mask],
            self.n_markers[mask],
            dict(self.single),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "revolution": int_list(self.revolution),
            "azimuth_index": int_list(self.azimuth_index),
            "station": int_list(self.station),
            "theta_deg": float_list(self.theta_deg),
            "point_mm": float_list(self.point_mm),
            "motion": float_list(self.motion),
            "slope_deg": float_list(self.slope_deg),
            "chord_scale": float_list(self.chord_scale),
            "n_markers": int_list(self.n_markers),
            "single": {str(k): int(v) for k, v in sorted(self.single.items())},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SectionSamples:
        n = len(data["revolution"])
        return cls(
            revolution=np.array(data["revolution"], dtype=np.int64),
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            station=np.array(data["station"], dtype=np.int64),
            theta_deg=np.array(data["theta_deg"], dtype=np.float64),
            point_mm=np.array(data["point_mm"], dtype=np.float64).reshape(n, 3),
            motion=np.array(data["motion"], dtype=np.float64).reshape(n, 3),
            slope_deg=np.array(data["slope_deg"], dtype=np.float64),
            chord_scale=np.array(data["chord_scale"], dtype=np.float64),
            n_markers=np.array(data["n_markers"], dtype=np.int64),
            single={int(k): int(v) for k, v in dict(data["single"]).items()},
        )


def _chord_line(chords: F64, points: F64) -> tuple[F64, F64]:
    """(P0 (3,), D (3,)): the least-squares line P(c) = P0 + c D through (n, 3) points at (n,) chords."""
    c = chords - chords.mean()
    d = (c[:, None] * (points - points.mean(axis=0))).sum(axis=0) / float(c @ c)
    p0 = points.mean(axis=0) - chords.mean() * d
    return np.asarray(p0, dtype=np.float64), np.asarray(d, dtype=np.float64)


def _blade_direction(points: F64) -> F64 | None:
    """Unit horizontal direction (3,) of the TLS line through (n, 3) points' XY, outwards; None if < 2."""
    if points.shape[0] < 2:
        return None
    xy = points[:, :2]
    centred = xy - xy.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if s[0] <= 0.0:
        return None
    d = vt[0]
    if float(d @ xy.mean(axis=0)) < 0.0:
        d = -d
    return np.array([d[0], d[1], 0.0])


def _slope_at(points: F64, hinge_offset_mm: float, radii: F64) -> F64:
    """dz/dr (dimensionless) at ``radii`` of a polynomial z(r) through (n, 3) pitch-axis points
    and the hinge (r = hinge offset, z = 0), degree min(3, n)."""
    r = np.concatenate([[hinge_offset_mm], np.hypot(points[:, 0], points[:, 1])])
    z = np.concatenate([[0.0], points[:, 2]])
    deg = int(min(3, points.shape[0]))
    if np.ptp(r) <= 0.0:
        return np.zeros_like(radii)
    poly = np.polynomial.Polynomial.fit(r, z, deg)
    return np.asarray(poly.deriv()(radii), dtype=np.float64)


def section_samples(
    points_hub: PointTable,
    stations: Sequence[TorsionStation],
    *,
    rotation: str,
    hinge_offset_mm: float,
    axis_marker_ids: Sequence[int] = (),
) -> SectionSamples:
    """Every frame's section pitch and pitch-axis point of each station (see the module docstring).

    points_hub: labelled HUB-frame points of one blade (others are ignored); stations: that
    blade's; axis_marker_ids: its markers at chord 0 that belong to no station (they help
    find the blade line and its slope). A station seen with markers at only one chord
    position in a frame is counted in ``single``.
    """
    sign = float(rotation_sign(rotation))
    chord_of = {m: c for st in stations for m, c in zip(st.marker_ids, st.chord_mm, strict=True)}
    axis_ids = [int(i) for i in axis_marker_ids if int(i) not in chord_of]
    # A station's own marker on the pitch axis stands for the station where it is seen alone.
    on_axis = {st.station: [m for m, c in zip(st.marker_ids, st.chord_mm, strict=True) if c == 0.0]
               for st in stations}  # fmt: skip
    wanted = np.isin(points_hub.marker_id, [*chord_of, *axis_ids])
    rev_all, az_all, mid_all = (
        points_hub.revolution[wanted],
        points_hub.azimuth_index[wanted],
        points_hub.marker_id[wanted],
    )
    xyz_all = points_hub.xyz_mm[wanted]
    out: dict[str, list[Any]] = {k: [] for k in ("rev", "az", "st", "theta", "p0", "m", "beta", "scale", "n")}
    single = {st.station: 0 for st in stations}
    if rev_all.size == 0:
        return _samples(out, single)
    keys = np.column_stack([rev_all, az_all])
    frames, inverse = np.unique(keys, axis=0, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(frames.shape[0] + 1))
    for g in range(frames.shape[0]):
        idx = order[bounds[g] : bounds[g + 1]]
        pos = {int(m): xyz_all[i] for m, i in zip(mid_all[idx], idx, strict=True)}
        fitted: list[tuple[int, F64, F64, int, F64]] = []
        for st in stations:
            seen = [(c, pos[m]) for m, c in zip(st.marker_ids, st.chord_mm, strict=True) if m in pos]
            chords = np.array([c for c, _ in seen])
            if len(seen) >= 2 and np.ptp(chords) > 0.0:
                pts = np.array([p for _, p in seen])
                p0, d = _chord_line(chords, pts)
                fitted.append((st.station, p0, d, len(seen), pts))
            elif seen:
                single[st.station] += 1
        if not fitted:
            continue
        done = {station for station, *_ in fitted}
        axis_pts = [pos[m] for m in axis_ids if m in pos]
        axis_pts += [pos[m] for st, ms in on_axis.items() if st not in done for m in ms if m in pos]
        axis_pts += [f[1] for f in fitted]
        ap = np.array(axis_pts)
        u_line = _blade_direction(ap)
        units = [u_line if u_line is not None else np.array([p0[0], p0[1], 0.0]) / np.hypot(p0[0], p0[1])
                 for _, p0, _, _, _ in fitted]  # fmt: skip
        # The span part of D is the blade line's secant between the markers' places along the
        # span: its slope is the tangent's midway (exactly, for a quadratic flap shape).
        mid = [float(np.hypot(p0[0], p0[1]) + 0.5 * (np.max((pts - p0) @ u) + np.min((pts - p0) @ u)))
               for (_, p0, _, _, pts), u in zip(fitted, units, strict=True)]  # fmt: skip
        slopes = _slope_at(ap, hinge_offset_mm, np.array(mid))
        for (station, p0, d, n_seen, _), slope, u in zip(fitted, slopes, units, strict=True):
            m = sign * np.cross(_Z, u)
            beta = float(np.arctan(slope))
            e_s = np.cos(beta) * u + np.sin(beta) * _Z
            n = _Z - e_s[2] * e_s
            n = n / np.linalg.norm(n)
            dm, dn = float(d @ m), float(d @ n)
            out["rev"].append(int(frames[g, 0]))
            out["az"].append(int(frames[g, 1]))
            out["st"].append(station)
            out["theta"].append(float(np.degrees(np.arctan2(dn, dm))))
            out["p0"].append(p0)
            out["m"].append(m)
            out["beta"].append(float(np.degrees(beta)))
            out["scale"].append(float(np.hypot(dm, dn)))
            out["n"].append(n_seen)
    return _samples(out, single)


def _samples(out: dict[str, list[Any]], single: dict[int, int]) -> SectionSamples:
    k = len(out["rev"])
    rev = np.array(out["rev"], dtype=np.int64)
    az = np.array(out["az"], dtype=np.int64)
    st = np.array(out["st"], dtype=np.int64)
    order = np.lexsort((st, az, rev))
    return SectionSamples(
        revolution=rev[order],
        azimuth_index=az[order],
        station=st[order],
        theta_deg=np.array(out["theta"], dtype=np.float64)[order],
        point_mm=np.array(out["p0"], dtype=np.float64).reshape(k, 3)[order],
        motion=np.array(out["m"], dtype=np.float64).reshape(k, 3)[order],
        slope_deg=np.array(out["beta"], dtype=np.float64)[order],
        chord_scale=np.array(out["scale"], dtype=np.float64)[order],
        n_markers=np.array(out["n"], dtype=np.int64)[order],
        single=single,
    )
