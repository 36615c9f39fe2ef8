"""The live fit: one revolution of a measurement session alone, against its reference.

While a session streams, each revolution is fitted as soon as its last pair is measured,
from that revolution's frames only (no rejection over revolutions: there is one):

- every marker's flap at every azimuth against the reference (``flap``: h = z' - z_ref, mm);
- each marked blade's flap mode at each azimuth, a hinge-constrained polynomial through that
  revolution's markers on the pitch axis (:func:`flapscope.analysis.modes.fit_mode`, order 4,
  lowered to what the markers carry), evaluated at the tip (r/R = 1: ``tip_flap_mm``) and at
  the track station r_s (campaign.json ``track``, 0.95 R by default: ``station_flap_mm``);
- the flap angles beta = atan2(h(r_s), r_s - e), their cone and 1/rev harmonics per blade,
  and the tip-path plane (every blade's angles together): the same chain as the session's
  rotor comparison (:func:`flapscope.analysis.track.compare_blades`), so that the mean over
  the revolutions of the live cone is the session's cone to the mode fits' linearity.

It is quick (milliseconds for a revolution of a few dozen frames) and pure: frames and a
:class:`~flapscope.pipeline.reference.ReferenceResult` in, a :class:`LiveRevolution` out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.analysis.modes import ModeFitFailure, fit_mode
from flapscope.analysis.track import RotorGeometry, compare_blades
from flapscope.formats import Campaign
from flapscope.pipeline.errors import ProcessingError
from flapscope.pipeline.frames import FramePoints
from flapscope.pipeline.labelling import axis_markers, label_frames
from flapscope.pipeline.reference import ReferenceResult
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import compute_flap
from flapscope.vision.measure import StereoRig

LIVE_FORMAT = "flapscope.live/1"
MODE_ORDER = 4


@dataclass(frozen=True)
class LiveAzimuth:
    """One marked blade at one azimuth index of the revolution."""

    blade: int
    azimuth_index: int
    psi_deg: float  # the blade's own azimuth
    tip_flap_mm: float  # its flap mode at r/R = 1
    station_flap_mm: float  # at the track station
    beta_deg: float  # atan2(station flap, r_s - e)
    markers: int  # markers on the pitch axis the mode went through

    def to_dict(self) -> dict[str, Any]:
        return {
            "blade": self.blade,
            "azimuth_index": self.azimuth_index,
            "psi_deg": self.psi_deg,
            "tip_flap_mm": self.tip_flap_mm,
            "station_flap_mm": self.station_flap_mm,
            "beta_deg": self.beta_deg,
            "markers": self.markers,
        }


@dataclass(frozen=True)
class LiveRevolution:
    """One revolution's live fit (see the module docstring); angles in degrees, lengths in mm.

    ``cone_deg``, ``tilt_1c_deg``, ``tilt_1s_deg``: the tip-path plane of that revolution
    (None when too few azimuths were measured for its series); ``blades``: per marked blade,
    its cone and 1/rev flapping; ``flap``: (marker_id, azimuth_index, r_mm, flap_mm) rows.
    """

    revolution: int
    frames: int
    station_r_over_R: float
    azimuths: tuple[LiveAzimuth, ...]
    cone_deg: float | None
    tilt_1c_deg: float | None
    tilt_1s_deg: float | None
    blades: Mapping[int, Mapping[str, float]]
    flap: tuple[tuple[int, int, float, float], ...]

    @property
    def tilt_deg(self) -> float | None:
        if self.tilt_1c_deg is None or self.tilt_1s_deg is None:
            return None
        return math.hypot(self.tilt_1c_deg, self.tilt_1s_deg)

    @property
    def tilt_azimuth_deg(self) -> float | None:
        if self.tilt_1c_deg is None or self.tilt_1s_deg is None:
            return None
        return math.degrees(math.atan2(self.tilt_1s_deg, self.tilt_1c_deg))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": LIVE_FORMAT,
            "revolution": self.revolution,
            "frames": self.frames,
            "station_r_over_R": self.station_r_over_R,
            "cone_deg": self.cone_deg,
            "tilt_1c_deg": self.tilt_1c_deg,
            "tilt_1s_deg": self.tilt_1s_deg,
            "tilt_deg": self.tilt_deg,
            "tilt_azimuth_deg": self.tilt_azimuth_deg,
            "blades": [{"blade": b, **dict(v)} for b, v in sorted(self.blades.items())],
            "azimuths": [a.to_dict() for a in self.azimuths],
            "flap": [
                {"marker_id": m, "azimuth_index": i, "r_mm": r, "flap_mm": h} for m, i, r, h in self.flap
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LiveRevolution:
        return cls(
            int(data["revolution"]),
            int(data["frames"]),
            float(data["station_r_over_R"]),
            tuple(
                LiveAzimuth(
                    int(a["blade"]),
                    int(a["azimuth_index"]),
                    float(a["psi_deg"]),
                    float(a["tip_flap_mm"]),
                    float(a["station_flap_mm"]),
                    float(a["beta_deg"]),
                    int(a["markers"]),
                )
                for a in data.get("azimuths", [])
            ),
            _opt(data.get("cone_deg")),
            _opt(data.get("tilt_1c_deg")),
            _opt(data.get("tilt_1s_deg")),
            {
                int(b["blade"]): {k: float(v) for k, v in b.items() if k != "blade"}
                for b in data.get("blades", [])
            },
            tuple(
                (int(f["marker_id"]), int(f["azimuth_index"]), float(f["r_mm"]), float(f["flap_mm"]))
                for f in data.get("flap", [])
            ),
        )


_SHAPES = {
    "uv_left": (2,),
    "uv_right": (2,),
    "xyz_rig_mm": (3,),
    "residual_px": (),
    "cov_mm2": (3, 3),
    "sigma_px": (2,),
}


def parse_points(data: Any, *, revolution: int, azimuth_index: int, where: str) -> FramePoints:
    """A frame's stage-1 result as a stream client sends it (``FramePoints.to_dict()`` without
    the slot: the keys of :meth:`FrameMeasurement.to_dict`), checked: every array of the same
    number of points, of its shape, finite. ValueError naming ``where`` and the field."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: points: must be an object (FramePoints.to_dict() of the pair)")
    missing = [k for k in _SHAPES if k not in data]
    if missing:
        raise ValueError(f"{where}: points: lacks {', '.join(repr(k) for k in missing)}")
    xyz = data["xyz_rig_mm"]
    if not isinstance(xyz, list):
        raise ValueError(f"{where}: points.xyz_rig_mm: must be a list of [x, y, z] (mm)")
    n = len(xyz)
    optional = {k: _SHAPES["cov_mm2"] for k in ("cov_calib_mm2",) if data.get(k) is not None}
    for key, shape in {**_SHAPES, **optional}.items():
        try:
            a = np.asarray(data[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: points.{key}: must be numbers") from None
        if a.shape != (n, *shape):
            want = " x ".join(str(d) for d in (n, *shape))
            raise ValueError(
                f"{where}: points.{key}: has shape {' x '.join(map(str, a.shape)) or 'scalar'}, not {want} "
                f"({n} point(s) in xyz_rig_mm)"
            )
        if not np.isfinite(a).all():
            raise ValueError(f"{where}: points.{key}: has a value that is not a finite number")
    group = data.get("group")
    if group is not None and (
        not isinstance(group, list) or len(group) != n or not all(isinstance(g, int) for g in group)
    ):
        raise ValueError(f"{where}: points.group: must be {n} integer(s), one a point")
    rejected = data.get("rejected", {})
    if not isinstance(rejected, Mapping) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in rejected.values()
    ):
        raise ValueError(f"{where}: points.rejected: must map a reason to a count (an integer >= 0)")
    return FramePoints.from_dict({**data, "revolution": revolution, "azimuth_index": azimuth_index})


def _opt(v: Any) -> float | None:
    return None if v is None else float(v)


def _mode_at(
    x: np.ndarray[Any, Any], h: np.ndarray[Any, Any], x_h: float, points: tuple[float, ...]
) -> list[float] | None:
    """The revolution's flap mode through (x, h) evaluated at ``points``: order 4, lowered to
    what the markers carry (at least one residual degree of freedom), None below order 1."""
    distinct = np.unique(np.round(x[x > x_h], 9)).size
    for order in range(min(MODE_ORDER, distinct - 1), 0, -1):
        try:
            fit = fit_mode(x, h, hinge_r_over_R=x_h, order=order, min_dof=1)
        except ModeFitFailure:
            continue
        return [float(fit.evaluate(p)) for p in points]
    return None


def live_revolution(
    campaign: Campaign,
    frames: Sequence[FramePoints],
    reference: ReferenceResult,
    *,
    rig: StereoRig | None = None,
    station_r_over_R: float | None = None,
) -> LiveRevolution:
    """The live fit of one revolution's measured frames (all of one revolution) against the
    reference; ProcessingError (a reason a person can act on) when nothing can be fitted."""
    revolutions = sorted({f.revolution for f in frames})
    if len(revolutions) != 1:
        raise ProcessingError(
            f"a live fit takes the frames of one revolution; these are of revolutions {revolutions}"
        )
    rev = revolutions[0]
    hub = reference.hub
    labelled = label_frames(
        frames,
        campaign,
        hub.origin_rig_mm,
        hub.axis_rig,
        bias=rig is not None,
        rig=rig,
        axis_is_up=True,
        x_axis=hub.R_hub_from_rig[0],
    )
    hub_points = hub.points_to_hub(labelled.points)
    rotor = campaign.rotor
    try:
        flap = compute_flap(
            hub_points,
            reference.heights,
            tip_radius_mm=rotor.tip_radius_mm,
            azimuths_per_rev=campaign.azimuths_per_rev,
            azimuth0_deg=campaign.azimuth0_deg,
            hinge_offset_mm=rotor.hinge_offset_mm,
        )
    except FitError as exc:
        raise ProcessingError(f"revolution {rev}: {exc}") from exc
    s = flap.samples
    x_s = campaign.track_settings.station_r_over_R if station_r_over_R is None else station_r_over_R
    r_tip = rotor.tip_radius_mm
    x_h = rotor.hinge_offset_mm / r_tip
    geo = RotorGeometry(
        r_tip,
        rotor.hinge_offset_mm,
        rotor.blade_count,
        campaign.azimuths_per_rev,
        campaign.azimuth0_deg,
        first_blade=min(campaign.marked_blades),
    )
    lever = x_s * r_tip - rotor.hinge_offset_mm
    azimuths: list[LiveAzimuth] = []
    station: dict[int, dict[int, float]] = {}
    for blade in campaign.marked_blades:
        on_axis = np.isin(s.marker_id, axis_markers(campaign, blade))
        station[blade] = {}
        for az in sorted({int(a) for a in s.azimuth_index[on_axis]}):
            sel = on_axis & (s.azimuth_index == az)
            at = _mode_at(s.r_mm[sel] / r_tip, s.flap_mm[sel], x_h, (1.0, x_s))
            if at is None:
                continue
            tip, at_station = at
            station[blade][az] = at_station
            azimuths.append(
                LiveAzimuth(
                    blade,
                    az,
                    geo.blade_psi(az, blade),
                    tip,
                    at_station,
                    math.degrees(math.atan2(at_station, lever)),
                    int(sel.sum()),
                )
            )
    if not azimuths:
        raise ProcessingError(
            f"revolution {rev}: no azimuth has enough markers on the pitch axis for a flap mode "
            f"({len(frames)} frame(s), {len(s)} flap sample(s))"
        )
    values, _ = compare_blades(
        {b: v for b, v in station.items() if v}, {}, geo, station_r_mm=x_s * r_tip, reference_blade=None
    )
    blades: dict[int, dict[str, float]] = {}
    for b in station:
        if ("cone", b) in values:
            blades[b] = {
                k: values[(key, b)]
                for k, key in (("cone_deg", "cone"), ("beta_1c_deg", "b1c"), ("beta_1s_deg", "b1s"))
                if (key, b) in values
            }
    order = np.lexsort((s.marker_id, s.azimuth_index))
    rows = tuple(
        (int(s.marker_id[i]), int(s.azimuth_index[i]), float(s.r_mm[i]), float(s.flap_mm[i])) for i in order
    )
    return LiveRevolution(
        rev,
        len(frames),
        float(x_s),
        tuple(azimuths),
        values.get(("tpp_cone",)),
        values.get(("tpp_1c",)),
        values.get(("tpp_1s",)),
        blades,
        rows,
    )


__all__ = ["LIVE_FORMAT", "LiveAzimuth", "LiveRevolution", "live_revolution", "parse_points"]
