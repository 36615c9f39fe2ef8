"""The synthetic rotor's truth of the blade comparisons: track, cone, flap harmonics, lag.

For every measurement state, marked blade b and azimuth index i (the trigger's), the blade
is at its own azimuth psi_i + b * 360 / B. Its flap at the station r_s (distance from the
shaft axis) is h = w(s*) - w_ref(s*): the blade's height at the arc length s* whose point is
r_s from the axis (found on the measured shape: a flapping blade shortens in plane, and
flap is a marker's height against its own reference height), minus the reference state's
at the same arc length, the same azimuth index and the same blade. Two values of each:

- ``model``: the noise-free model shapes at the nominal azimuth (the reference's model);
- ``expected``: the mean over the session's rendered frames at that azimuth index of each
  frame's h (its revolution scatter and trigger jitter included), against the mean of the
  reference session's rendered frames there. This is what a perfect measurement of the
  campaign's frames gives, and what tests compare with.

Flap angles beta = atan2(h, r_s - e) (deg); the cone beta0 and the 1/rev harmonics beta1c,
beta1s of beta(psi) = beta0 + beta1c cos psi + beta1s sin psi + ..., psi the blade's own
azimuth (:func:`flapscope.rotor.periodic.flap_harmonics`); the tip-path plane the same fit
to every blade's angles together. Track per disk azimuth psi_j: the blade's h when it is
itself at psi_j minus the marked blades' mean there; the expected values at azimuths that
are not the blade's own triggers come from the trigonometric interpolation of its own
(:func:`flapscope.rotor.periodic.fit_periodic`), when every azimuth of it was rendered.
Lag is positive in the direction of rotation (the pipeline's sign), against the reference.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.rotor.errors import FitError
from flapscope.rotor.periodic import PeriodicFit, fit_periodic, flap_harmonics
from flapscope.synth.blades import deflection_at, station_arc_mm
from flapscope.synth.config import State
from flapscope.synth.flap import BladeShape
from flapscope.synth.rig import SyntheticRig

DEFAULT_STATION_R_OVER_R = 0.95


@dataclass(frozen=True)
class StationValue:
    """One blade at one azimuth: station flap (mm) and lag (deg), model and expected (None
    where no frames give it)."""

    flap_model_mm: float
    lag_model_deg: float
    flap_expected_mm: float | None
    lag_expected_deg: float | None


def _mean_shape(shapes: Sequence[BladeShape]) -> BladeShape:
    """The shape whose deflection is the mean of ``shapes``' (deflection is linear in them)."""
    n = len(shapes)
    return BladeShape(
        float(sum(s.rigid_mm for s in shapes)) / n,
        float(sum(s.elastic_mm for s in shapes)) / n,
        float(sum(s.lag_deg for s in shapes)) / n,
        float(sum(s.pitch_deg for s in shapes)) / n,
        float(sum(s.azimuth_deg for s in shapes)) / n,
    )


class RotorTruth:
    """The truth of one rig's rendered campaign at station ``r_s`` (see the module docstring).

    ``rendered``: per session label, the (revolution, azimuth index) frames rendered.
    """

    def __init__(
        self, rig: SyntheticRig, rendered: dict[str, set[tuple[int, int]]], *, station_r_mm: float
    ) -> None:
        self.rig = rig
        self.r_s = float(station_r_mm)
        self.lever = self.r_s - rig.rotor.hinge_offset_mm
        self.blades = tuple(lay.blade for lay in rig.layouts)
        self.n_az = rig.rotor.azimuths_per_rev
        self.by_az: dict[str, dict[int, list[int]]] = {}
        for label, frames in rendered.items():
            by: dict[int, list[int]] = defaultdict(list)
            for rev, az in sorted(frames):
                by[az].append(rev)
            self.by_az[label] = dict(by)

    def _h(self, shape: BladeShape, ref: BladeShape) -> float:
        s = station_arc_mm(self.rig.rotor, self.rig.basis, shape, self.r_s)
        return deflection_at(self.rig.basis, shape, s) - deflection_at(self.rig.basis, ref, s)

    def own(self, state: State, blade: int, azimuth_index: int) -> StationValue:
        """Blade ``blade`` at azimuth index i, its own azimuth psi_i + blade * 360 / B."""
        rig = self.rig
        psi = rig.blade_azimuth_deg(azimuth_index, blade)
        model = rig.blade_model_shape(state, blade, psi)
        ref_model = rig.blade_model_shape(rig.reference, blade, psi)
        h_model = self._h(model, ref_model)
        lag_model = -(model.lag_deg - ref_model.lag_deg)
        revs = self.by_az.get(state.label, {}).get(azimuth_index, [])
        ref_revs = self.by_az.get(rig.reference.label, {}).get(azimuth_index, [])
        if not revs or not ref_revs:
            return StationValue(h_model, lag_model, None, None)
        ref_mean = _mean_shape(
            [rig.blade_frame_shape(rig.reference, r, azimuth_index, blade) for r in ref_revs]
        )
        shapes = [rig.blade_frame_shape(state, r, azimuth_index, blade) for r in revs]
        h = float(np.mean([self._h(s, ref_mean) for s in shapes]))
        lag = -(float(np.mean([s.lag_deg for s in shapes])) - ref_mean.lag_deg)
        return StationValue(h_model, lag_model, h, lag)

    def at_disk(self, state: State, blade: int, psi_deg: float) -> tuple[float, float]:
        """(station flap mm, lag deg) of the model blade at any azimuth of its own."""
        rig = self.rig
        model = rig.blade_model_shape(state, blade, psi_deg)
        ref = rig.blade_model_shape(rig.reference, blade, psi_deg)
        return self._h(model, ref), -(model.lag_deg - ref.lag_deg)

    def beta_deg(self, h_mm: float) -> float:
        return math.degrees(math.atan2(h_mm, self.lever))


def _fit_or_none(
    psi: list[float], y: list[float | None], per_rev: int, *, kmax: int | None
) -> PeriodicFit | None:
    pairs = [(p, v) for p, v in zip(psi, y, strict=True) if v is not None]
    if not pairs:
        return None
    try:
        return fit_periodic([p for p, _ in pairs], [v for _, v in pairs], per_rev=per_rev, kmax=kmax)
    except FitError:
        return None


def _harm(psi: list[float], beta: list[float | None], per_rev: int) -> PeriodicFit | None:
    pairs = [(p, v) for p, v in zip(psi, beta, strict=True) if v is not None]
    if not pairs:
        return None
    return flap_harmonics([p for p, _ in pairs], [v for _, v in pairs], per_rev=per_rev)


def rotor_truth(
    rig: SyntheticRig,
    rendered: dict[str, set[tuple[int, int]]],
    *,
    station_r_over_R: float = DEFAULT_STATION_R_OVER_R,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """(track rows, rotor.json) of the rig's measurement states; see the module docstring.

    Track rows: one per session, disk azimuth index j and marked blade, the blade at psi_j.
    """
    truth = RotorTruth(rig, rendered, station_r_mm=station_r_over_R * rig.rotor.tip_radius_mm)
    n_az = truth.n_az
    rows: list[dict[str, Any]] = []
    sessions: list[dict[str, Any]] = []
    for state in rig.states:
        if state.role != "measurement":
            continue
        own = {(b, i): truth.own(state, b, i) for b in truth.blades for i in range(n_az)}
        psi_own = {b: [rig.blade_azimuth_deg(i, b) for i in range(n_az)] for b in truth.blades}
        blades_doc = []
        tpp_psi: dict[str, list[float]] = {"model": [], "expected": []}
        tpp_beta: dict[str, list[float | None]] = {"model": [], "expected": []}
        interp: dict[int, PeriodicFit | None] = {}
        interp_lag: dict[int, PeriodicFit | None] = {}
        for b in truth.blades:
            vals = [own[(b, i)] for i in range(n_az)]
            full = all(v.flap_expected_mm is not None for v in vals)
            interp[b] = (
                _fit_or_none(psi_own[b], [v.flap_expected_mm for v in vals], n_az, kmax=None)
                if full
                else None
            )
            interp_lag[b] = (
                _fit_or_none(psi_own[b], [v.lag_expected_deg for v in vals], n_az, kmax=None)
                if full
                else None
            )
            doc: dict[str, Any] = {"blade": b}
            for kind in ("model", "expected"):
                h = [v.flap_model_mm if kind == "model" else v.flap_expected_mm for v in vals]
                beta = [None if x is None else truth.beta_deg(x) for x in h]
                fit = _harm(psi_own[b], beta, n_az)
                lags = [v.lag_model_deg if kind == "model" else v.lag_expected_deg for v in vals]
                known = [x for x in lags if x is not None]
                doc[kind] = {
                    "cone_deg": None if fit is None else fit.offset,
                    "beta_1c_deg": None if fit is None else fit.harmonic(1)[0],
                    "beta_1s_deg": None if fit is None else fit.harmonic(1)[1],
                    "lag_deg": float(np.mean(known)) if known else None,
                    "azimuths": sum(x is not None for x in beta),
                }
                tpp_psi[kind] += psi_own[b]
                tpp_beta[kind] += beta
            blades_doc.append(doc)
        tpp: dict[str, Any] = {}
        for kind in ("model", "expected"):
            fit = _harm(tpp_psi[kind], tpp_beta[kind], n_az)
            tpp[kind] = (
                None
                if fit is None
                else {
                    "cone_deg": fit.offset,
                    "tilt_1c_deg": fit.harmonic(1)[0],
                    "tilt_1s_deg": fit.harmonic(1)[1],
                }
            )
            lags = [d[kind]["lag_deg"] for d in blades_doc]
            if all(x is not None for x in lags):
                mean_lag = float(np.mean(np.array(lags, dtype=np.float64)))
                for d in blades_doc:
                    d[kind]["lag_split_deg"] = d[kind]["lag_deg"] - mean_lag
        sessions.append({"session": state.label, "blades": blades_doc, "tip_path_plane": tpp})
        # Track on the disk grid: each blade when it is itself at psi_j.
        for j in range(n_az):
            psi_j = rig.rotor.azimuth_deg(j)
            per: dict[int, dict[str, Any]] = {}
            for b in truth.blades:
                h_m, lag_m = truth.at_disk(state, b, psi_j)
                i = (j - b * n_az / rig.rotor.blade_count) % n_az
                on_grid = abs(i - round(i)) < 1e-9
                if on_grid:
                    v = own[(b, round(i) % n_az)]
                    h_e, lag_e = v.flap_expected_mm, v.lag_expected_deg
                else:
                    fit, fit_l = interp[b], interp_lag[b]
                    h_e = None if fit is None else float(fit.evaluate(psi_j + 0.0))
                    lag_e = None if fit_l is None else float(fit_l.evaluate(psi_j))
                per[b] = {"flap_model_mm": h_m, "lag_model_deg": lag_m, "flap_expected_mm": h_e,
                          "lag_expected_deg": lag_e, "interpolated": not on_grid}  # fmt: skip
            mean_m = float(np.mean([p["flap_model_mm"] for p in per.values()]))
            exp = [p["flap_expected_mm"] for p in per.values()]
            mean_e = float(np.mean(exp)) if all(x is not None for x in exp) else None
            for b, p in per.items():
                rows.append(
                    {
                        "session": state.label,
                        "azimuth_index": j,
                        "azimuth_deg": psi_j,
                        "blade": b,
                        "station_r_mm": truth.r_s,
                        **p,
                        "track_model_mm": p["flap_model_mm"] - mean_m,
                        "track_expected_mm": None
                        if mean_e is None or p["flap_expected_mm"] is None
                        else p["flap_expected_mm"] - mean_e,
                    }
                )
    doc_all = {
        "station_r_mm": truth.r_s,
        "station_r_over_R": station_r_over_R,
        "hinge_offset_mm": rig.rotor.hinge_offset_mm,
        "blades": list(truth.blades),
        "sessions": sessions,
    }
    return rows, doc_all


__all__ = ["DEFAULT_STATION_R_OVER_R", "RotorTruth", "StationValue", "rotor_truth"]
