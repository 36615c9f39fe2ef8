"""The blades compared: track, cone and flap harmonics, tip-path plane, lag split, with U95.

Each blade's flap at the station r_s (0.95 R unless campaign.json ``track`` says otherwise)
is its mode fit at that azimuth evaluated at r_s / R, h(r_s, psi), psi the blade's own
azimuth (psi_i + b * 360 / B at azimuth index i). From it:

- the flap angle about the hinge, beta(psi) = atan2(h(r_s, psi), r_s - e) (e the hinge
  offset): a blade line from the hinge to the station's point; its Fourier series over the
  blade's own azimuths beta(psi) = beta0 + beta1c cos psi + beta1s sin psi + ... (up to
  3/rev, :func:`flapscope.rotor.periodic.flap_harmonics`) gives the cone beta0 and the
  1/rev flapping beta1c, beta1s;
- the tip-path plane: the same series fitted to every blade's angles together (its cone and
  its tilt, ``tilt_1c`` and ``tilt_1s``; the plane is highest at psi = atan2(1s, 1c));
- the track at each disk azimuth psi_j: blade b's h when it is itself at psi_j, minus the
  marked blades' mean there (``track``) or minus a chosen reference blade's (``split``). A
  blade is at a trigger's azimuth only when 360 / B is a whole number of trigger steps;
  otherwise its h there is the trigonometric interpolation of its own azimuths'
  (:func:`flapscope.rotor.periodic.fit_periodic`, exact for flap with no harmonic above M/2);
- the lag split, the same with each blade's lead-lag, and the harmonics of each blade's
  split around the disk (a 1/rev split is a blade flying out of plane, not just high).

Every value has its U95 (:mod:`flapscope.analysis.u95`): the whole chain is computed again
from each revolution's flap samples alone (the station flap from a mode fit to that
revolution's markers), and each value's scatter over the revolutions gives it.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.analysis.accuracy import flap_angle_deg
from flapscope.analysis.modes import ModeFitFailure, ModeSet, fit_mode
from flapscope.analysis.u95 import expanded_u95
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapSamples
from flapscope.rotor.leadlag import LeadLagTable
from flapscope.rotor.periodic import PeriodicFit, fit_periodic, flap_harmonics

#: Harmonics of the blades' splits around the disk reported (0: the mean split).
SPLIT_HARMONICS = 4
Key = tuple[Any, ...]


@dataclass(frozen=True)
class RotorGeometry:
    """What the comparison needs of the campaign: R, e (mm), B, M, azimuth 0 (deg)."""

    tip_radius_mm: float
    hinge_offset_mm: float
    blade_count: int
    azimuths_per_rev: int
    azimuth0_deg: float = 0.0
    first_blade: int = 0  # the lowest-numbered marked blade: psi is its azimuth

    def psi(self, azimuth_index: int) -> float:
        return self.azimuth0_deg + azimuth_index * 360.0 / self.azimuths_per_rev

    def offset(self, blade: int) -> int:
        return (blade - self.first_blade) % self.blade_count

    def blade_psi(self, azimuth_index: int, blade: int) -> float:
        """Blade ``blade``'s own azimuth at an azimuth index: psi + (blade - first) * 360 / B."""
        return self.psi(azimuth_index) + self.offset(blade) * 360.0 / self.blade_count

    def own_index(self, disk_index: int, blade: int) -> int | None:
        """The azimuth index at which blade ``blade`` is at disk azimuth index j (None when
        360 / B is not a whole number of trigger steps)."""
        i = disk_index - self.offset(blade) * self.azimuths_per_rev / self.blade_count
        return round(i) % self.azimuths_per_rev if abs(i - round(i)) < 1e-9 else None


@dataclass(frozen=True)
class BladeInput:
    """One blade's inputs: its mode fits, its flap samples (every revolution) and its lead-lag."""

    blade: int
    modes: ModeSet
    samples: FlapSamples
    leadlag: LeadLagTable | None = None


def _station_mean(modes: ModeSet, x_s: float) -> dict[int, float]:
    return {int(f.azimuth_index): float(f.evaluate(x_s)) for f in modes.fits if f.azimuth_index is not None}


def _station_per_revolution(
    samples: FlapSamples, *, x_s: float, x_h: float, order: int, tip_radius_mm: float, min_dof: int = 1
) -> dict[int, dict[int, float]]:
    """Per revolution and azimuth index, the station flap of that revolution's markers alone."""
    out: dict[int, dict[int, float]] = defaultdict(dict)
    used = samples.select(samples.used)
    keys = np.column_stack([used.revolution, used.azimuth_index])
    if keys.size == 0:
        return {}
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    for g in range(uniq.shape[0]):
        sel = inverse.ravel() == g
        try:
            fit = fit_mode(
                used.r_mm[sel] / tip_radius_mm,
                used.flap_mm[sel],
                hinge_r_over_R=x_h,
                order=order,
                min_dof=min_dof,
            )
        except ModeFitFailure:
            continue
        out[int(uniq[g, 0])][int(uniq[g, 1])] = float(fit.evaluate(x_s))
    return dict(out)


def _lag_per_revolution(ll: LeadLagTable) -> dict[int, dict[int, float]]:
    out: dict[int, dict[int, float]] = defaultdict(dict)
    for rev, az, lag, ok in zip(
        ll.sample_revolution, ll.sample_azimuth_index, ll.sample_lag_deg, ll.sample_used, strict=True
    ):
        if ok:
            out[int(rev)][int(az)] = float(lag)
    return dict(out)


def _own_fit(values: Mapping[int, float], blade: int, geo: RotorGeometry) -> PeriodicFit | None:
    if not values:
        return None
    idx = sorted(values)
    try:
        return fit_periodic(
            [geo.blade_psi(i, blade) for i in idx], [values[i] for i in idx], per_rev=geo.azimuths_per_rev
        )
    except FitError:
        return None


def _at_disk(
    values: Mapping[int, float], fit: PeriodicFit | None, j: int, blade: int, geo: RotorGeometry
) -> tuple[float | None, bool]:
    """Blade ``blade``'s value at disk azimuth index j: its own sample there, or the series'."""
    i = geo.own_index(j, blade)
    if i is not None:
        return values.get(i), False
    return (None if fit is None else float(fit.evaluate(geo.psi(j)))), True


def compare_blades(
    flap: Mapping[int, Mapping[int, float]],
    lag: Mapping[int, Mapping[int, float]],
    geo: RotorGeometry,
    *,
    station_r_mm: float,
    reference_blade: int | None,
) -> tuple[dict[Key, float], dict[Key, bool]]:
    """Every compared value from station flaps ``flap[blade][azimuth index]`` (mm) and lags
    ``lag[blade][azimuth index]`` (deg): a flat dict by key, and which disk values were
    interpolated. See :func:`rotor_comparison` for the keys."""
    out: dict[Key, float] = {}
    interpolated: dict[Key, bool] = {}
    blades = sorted(flap)
    lever = station_r_mm - geo.hinge_offset_mm
    m = geo.azimuths_per_rev
    all_psi: list[float] = []
    all_beta: list[float] = []
    for b in blades:
        idx = sorted(flap[b])
        if not idx:
            continue
        psi = [geo.blade_psi(i, b) for i in idx]
        beta = [math.degrees(math.atan2(flap[b][i], lever)) for i in idx]
        all_psi += psi
        all_beta += beta
        try:
            fit = flap_harmonics(psi, beta, per_rev=m)
        except FitError:
            continue
        out[("cone", b)] = fit.offset
        out[("azimuths", b)] = float(len(idx))
        for k, name in ((1, "1"), (2, "2")):
            if fit.kmax >= k:
                out[(f"b{name}c", b)], out[(f"b{name}s", b)] = fit.harmonic(k)
    if all_psi:
        try:
            tpp = flap_harmonics(all_psi, all_beta, per_rev=m)
            out[("tpp_cone",)] = tpp.offset
            if tpp.kmax >= 1:
                c, s = tpp.harmonic(1)
                out[("tpp_1c",)], out[("tpp_1s",)] = c, s
                out[("tpp_tilt",)] = math.hypot(c, s)
        except FitError:
            pass
    fits = {b: _own_fit(flap[b], b, geo) for b in blades}
    lag_fits = {b: _own_fit(lag.get(b, {}), b, geo) for b in blades}
    split_series: dict[int, list[tuple[float, float]]] = defaultdict(list)
    track_sum: dict[int, list[float]] = defaultdict(list)
    split_sum: dict[int, list[float]] = defaultdict(list)
    for j in range(m):
        tips: dict[int, float] = {}
        lags: dict[int, float] = {}
        for b in blades:
            h, interp = _at_disk(flap[b], fits[b], j, b, geo)
            if h is not None:
                tips[b] = h
                out[("tip", j, b)] = h
                interpolated[("tip", j, b)] = interp
            lg, _ = _at_disk(lag.get(b, {}), lag_fits[b], j, b, geo)
            if lg is not None:
                lags[b] = lg
                out[("lag", j, b)] = lg
        if len(tips) == len(blades):
            mean = float(np.mean(list(tips.values())))
            base = mean if reference_blade is None or reference_blade not in tips else tips[reference_blade]
            for b, h in tips.items():
                out[("track", j, b)] = h - mean
                out[("split", j, b)] = h - base
                track_sum[b].append(h - mean)
                split_sum[b].append(h - base)
                split_series[b].append((geo.psi(j), h - base))
        if len(lags) == len(blades):
            mean_l = float(np.mean(list(lags.values())))
            for b, lg in lags.items():
                out[("lag_split", j, b)] = lg - mean_l
    for b in blades:
        if track_sum[b]:
            out[("track_mean", b)] = float(np.mean(track_sum[b]))
            out[("split_mean", b)] = float(np.mean(split_sum[b]))
        own_lags = list(lag.get(b, {}).values())
        if own_lags:
            out[("lag_mean", b)] = float(np.mean(own_lags))
        pts = split_series[b]
        if len(pts) >= 1:
            try:
                fit = fit_periodic([p for p, _ in pts], [v for _, v in pts], per_rev=m, kmax=SPLIT_HARMONICS)
            except FitError:
                continue
            for k in range(fit.kmax + 1):
                c, s = fit.harmonic(k)
                out[("hc", b, k)], out[("hs", b, k)] = c, s
                out[("ha", b, k)] = abs(c) if k == 0 else math.hypot(c, s)
    lag_means = {b: out[("lag_mean", b)] for b in blades if ("lag_mean", b) in out}
    if len(lag_means) == len(blades) and lag_means:
        base_l = (
            float(np.mean(list(lag_means.values())))
            if reference_blade is None or reference_blade not in lag_means
            else lag_means[reference_blade]
        )
        for b, v in lag_means.items():
            out[("lag_split_mean", b)] = v - base_l
    return out, interpolated


@dataclass(frozen=True)
class Comparison:
    """The compared values (:func:`compare_blades`' keys), their U95 and the revolutions used."""

    values: dict[Key, float]
    u95: dict[Key, float | None]
    interpolated: dict[Key, bool]
    revolutions: int

    def get(self, *key: Any) -> float | None:
        return self.values.get(tuple(key))

    def u(self, *key: Any) -> float | None:
        return self.u95.get(tuple(key))


def rotor_comparison(
    blades: Sequence[BladeInput],
    geo: RotorGeometry,
    *,
    station_r_mm: float,
    reference_blade: int | None = None,
) -> Comparison:
    """The blades compared (module docstring), each value with its U95 over revolutions.

    Keys: ("cone", b), ("b1c", b), ("b1s", b), ("b2c", b), ("b2s", b), ("azimuths", b):
    flap angles (deg); ("tpp_cone",), ("tpp_1c",), ("tpp_1s",), ("tpp_tilt",): the tip-path
    plane (deg); ("tip", j, b), ("track", j, b), ("split", j, b) (mm), ("lag", j, b),
    ("lag_split", j, b) (deg) at disk azimuth index j; ("track_mean", b), ("split_mean", b)
    (mm), ("lag_mean", b), ("lag_split_mean", b) (deg) averaged round the disk;
    ("hc", b, k), ("hs", b, k), ("ha", b, k): cosine, sine and amplitude (mm) of harmonic k
    of blade b's split round the disk.
    """
    x_s = station_r_mm / geo.tip_radius_mm
    x_h = geo.hinge_offset_mm / geo.tip_radius_mm
    flap = {bi.blade: _station_mean(bi.modes, x_s) for bi in blades}
    lag = {
        bi.blade: (
            {}
            if bi.leadlag is None
            else {int(a): float(v) for a, v in zip(bi.leadlag.azimuth_index, bi.leadlag.lag_deg, strict=True)}
        )
        for bi in blades
    }
    values, interpolated = compare_blades(
        flap, lag, geo, station_r_mm=station_r_mm, reference_blade=reference_blade
    )
    per_flap = {
        bi.blade: _station_per_revolution(
            bi.samples, x_s=x_s, x_h=x_h, order=bi.modes.order, tip_radius_mm=geo.tip_radius_mm
        )
        for bi in blades
    }
    per_lag = {bi.blade: ({} if bi.leadlag is None else _lag_per_revolution(bi.leadlag)) for bi in blades}
    revs = sorted({r for d in per_flap.values() for r in d})
    rev_values: dict[Key, list[float]] = defaultdict(list)
    for r in revs:
        fl = {b: per_flap[b].get(r, {}) for b in flap}
        lg = {b: per_lag[b].get(r, {}) for b in flap}
        try:
            one, _ = compare_blades(fl, lg, geo, station_r_mm=station_r_mm, reference_blade=reference_blade)
        except FitError:
            continue
        for k, v in one.items():
            rev_values[k].append(v)
    u95 = {k: expanded_u95(rev_values.get(k, [])) for k in values}
    return Comparison(values, u95, interpolated, len(revs))


def paper_angle_deg(dh_mm: float | None, lever_mm: float) -> float | None:
    """The paper's Table 3 conversion (its eq. 19) of a flap difference dh over a lever L:
    2 arcsin(|dh| / 2 L), signed as dh (None for None)."""
    if dh_mm is None:
        return None
    return math.copysign(float(flap_angle_deg(dh_mm, blade_length_mm=lever_mm, hinge_length_mm=0.0)), dh_mm)


__all__ = [
    "SPLIT_HARMONICS",
    "BladeInput",
    "Comparison",
    "RotorGeometry",
    "compare_blades",
    "paper_angle_deg",
    "rotor_comparison",
]
