"""Does the uncertainty budget hold the truth? One seed of the synthetic rig, every interval checked.

A seed is a whole campaign of the small rig's reference, 4 deg (from below) and the same
with 1 deg of cyclic, a few revolutions each, measured without rendering
(:mod:`flapscope.synth.measured`): its calibration solved from noisy corners by the
product's own bundle adjustment (so the calibration's error differs from seed to seed and
is part of what is covered), marker centres with the detector's noise, frames dropped as
the small preset drops them, then the product's pipeline from labelling to cyclic deltas.
Each published 95 % interval (estimate +- U95) is compared with the rig's truth:

- ``flap``: every row of both measurement sessions against the model flap (the state's
  long-run mean: the revolutions' own scatter is what the type A part covers);
- ``harmonic cos/sin``: every a_k, b_k (k = 1..8) of every marker's law against the model
  flap's (its exact DFT over the 18 azimuths); ``harmonic amplitude`` and ``harmonic
  phase``: the harmonics whose true amplitude is at least 4 of its standard uncertainties
  (a first-order interval means nothing for an amplitude in the noise: those are marked
  within the noise, and their cos/sin components are covered above);
- ``cyclic delta``: the deltas at r/R = 0.7 (through the mode fits) and every marker's,
  against the model's; ``cyclic fit``: d0, d2, d3 of both against the fit of the true deltas;
- ``mode station``: the mode fits' flap at r/R = 0.3, 0.5, 0.7, 0.9 against the model's.

Estimates whose uncertainty is unknown (one revolution) are counted apart, never as held.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from flapscope.analysis.cyclic import fit_cyclic_sine
from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.analysis.harmonics import fit_harmonics
from flapscope.formats import Calibration
from flapscope.pipeline import cyclic_deltas, reference_result, session_result
from flapscope.pipeline.session import SessionResult
from flapscope.synth.config import State, preset
from flapscope.synth.measured import FrameSimulator, session_of, simulated_calibration
from flapscope.synth.rig import SyntheticRig
from flapscope.vision.measure import StereoRig

F64 = NDArray[np.float64]
LABELS = ("50rpm-col0", "750rpm-col4-down", "750rpm-col4-down-cyc1.0")
QUANTITIES = (
    "flap",
    "harmonic cos/sin",
    "harmonic amplitude",
    "harmonic phase",
    "cyclic delta",
    "cyclic fit",
    "mode station",
)


@dataclass(frozen=True)
class CoverageConfig:
    """One coverage run's rig and noise: revolutions a session, centre noise (px), calibration
    corner noise (px) and pairs, markers on the blade (the small rig's 17, or fewer spread over
    the same span), frames dropped a session (at random)."""

    revolutions: int = 4
    sigma_px: float = 0.02
    corner_noise_px: float = 0.04
    calibration_pairs: int = 12
    markers: int = 17
    dropped: int = 1


@dataclass
class Checks:
    """One quantity's intervals: error (estimate - truth), U95, and how many were unknown."""

    error: list[float] = field(default_factory=list)
    u95: list[float] = field(default_factory=list)
    unknown: int = 0

    def add(self, estimate: F64, u95: F64, truth: F64) -> None:
        e = np.atleast_1d(np.asarray(estimate, dtype=np.float64) - np.asarray(truth, dtype=np.float64))
        u = np.atleast_1d(np.asarray(u95, dtype=np.float64))
        known = np.isfinite(u)
        self.unknown += int((~known).sum())
        self.error.extend(e[known].tolist())
        self.u95.extend(u[known].tolist())

    def extend(self, other: Checks) -> None:
        self.error.extend(other.error)
        self.u95.extend(other.u95)
        self.unknown += other.unknown

    @property
    def n(self) -> int:
        return len(self.error)

    def coverage(self) -> float:
        e, u = np.abs(np.array(self.error)), np.array(self.u95)
        return float(np.mean(e <= u)) if e.size else float("nan")


def coverage_rig(seed: int, config: CoverageConfig) -> SyntheticRig:
    """The small preset's rig with the three states of :data:`LABELS` and ``config``'s markers."""
    p = preset("small")
    rotor = p.rotor
    if config.markers != rotor.marker_count:
        span = rotor.marker_pitch_mm * (rotor.marker_count - 1)
        rotor = replace(rotor, marker_count=config.markers, marker_pitch_mm=span / (config.markers - 1))
    states = tuple(s for s in p.states if s.label in LABELS)
    options = replace(p.options, revolutions=config.revolutions)
    return SyntheticRig(p.rig, rotor, p.flap, states, seed=seed, name=f"coverage-{seed}", options=options)


def _true_at_radius(rig: SyntheticRig, state: State, az: int, x: float) -> float:
    """The model flap at in-plane r/R = x of the state's blade (the mode fits' abscissa)."""
    shape = rig.model_shape(state, az)
    target = x * rig.rotor.tip_radius_mm - rig.rotor.hinge_offset_mm
    lo, hi = 0.0, 2.0 * rig.rotor.tip_radius_mm
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(rig.basis.inplane(shape, np.array([mid]))[0]) < target:
            lo = mid
        else:
            hi = mid
    s = np.array([0.5 * (lo + hi)])
    ref = rig.model_shape(rig.reference, az)
    return float(rig.basis.deflection(shape, s)[0] - rig.basis.deflection(ref, s)[0])


def _true_law(rig: SyntheticRig, state: State, marker_index: int) -> F64:
    """(a_1, b_1, ..., a_K, b_K) of the model flap of one marker over the azimuths."""
    m = rig.rotor.azimuths_per_rev
    h = np.array([rig.true_flap_mm(state, az)[marker_index] for az in range(m)])
    psi = np.array([rig.rotor.azimuth_deg(az) for az in range(m)])
    fit = fit_harmonics(psi, h, azimuths_per_rev=m, min_dof=0)
    return np.array([v for hh in fit.harmonics for v in (hh.a_cos_mm, hh.b_sin_mm)])


def _session_checks(rig: SyntheticRig, state: State, result: SessionResult, out: dict[str, Checks]) -> None:
    t = result.flap.table
    b = t.budget()
    truth = np.array(
        [
            rig.true_flap_mm(state, int(a))[int(m) - 1]
            for a, m in zip(t.azimuth_index, t.marker_id, strict=True)
        ]
    )
    out["flap"].add(t.flap_mm, b.u95, truth)
    for law in result.laws.laws:
        fit = law.harmonic_fit
        if fit is None or fit.errors is None:
            continue
        true_ab = _true_law(rig, state, law.marker_id - 1)
        est = np.array([v for h in fit.harmonics for v in (h.a_cos_mm, h.b_sin_mm)])
        u95 = np.array([v for h in fit.harmonics for v in (h.a_cos_u95_mm, h.b_sin_u95_mm)], dtype=float)
        out["harmonic cos/sin"].add(est, np.where(np.isnan(u95), np.nan, u95), true_ab)
        bud = fit.errors.budget()
        for i, h in enumerate(fit.harmonics):
            ta, tb = true_ab[2 * i], true_ab[2 * i + 1]
            amp = float(np.hypot(ta, tb))
            sigma = float(np.hypot(bud.u[1 + 2 * i], bud.u[2 + 2 * i]) / np.sqrt(2.0))
            if not amp >= 4.0 * sigma:
                continue
            out["harmonic amplitude"].add(
                np.array(h.amplitude_mm), np.array(_nan(h.amplitude_u95_mm)), np.array(amp)
            )
            phase = float(np.degrees(np.arctan2(ta, tb)))
            d = (h.phase_deg - phase + 180.0) % 360.0 - 180.0
            out["harmonic phase"].add(np.array(d), np.array(_nan(h.phase_u95_deg)), np.array(0.0))
    modes = result.modes
    for f in modes.fits:
        assert f.azimuth_index is not None
        st = f.station_errors(modes.stations)
        if st is None:
            continue
        truth_st = np.array([_true_at_radius(rig, state, f.azimuth_index, x) for x in modes.stations])
        out["mode station"].add(f.evaluate(np.array(modes.stations)), st.budget().u95, truth_st)


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


def _cyclic_checks(rig: SyntheticRig, cyclic: CyclicResults, out: dict[str, Checks]) -> None:
    for r in cyclic.results:
        if r.fit is None or r.deltas is None or r.base_label is None or r.r_over_R is None:
            continue
        cyc, base = rig.state(r.label), rig.state(r.base_label)
        d = r.deltas
        x = r.r_over_R
        truth = np.array(
            [
                _true_at_radius(rig, cyc, int(a), x) - _true_at_radius(rig, base, int(a), x)
                for a in d.azimuth_index
            ]
        )
        out["cyclic delta"].add(d.delta_mm, d.u95(), truth)
        _fit_check(r.fit, d.azimuth_deg, truth, out["cyclic fit"])
        for m in r.per_marker:
            s = m.series
            tm = np.array(
                [
                    rig.true_flap_mm(cyc, int(a))[m.marker_id - 1]
                    - rig.true_flap_mm(base, int(a))[m.marker_id - 1]
                    for a in s.azimuth_index
                ]
            )
            out["cyclic delta"].add(s.delta_mm, s.u95(), tm)
            if m.fit is not None:
                _fit_check(m.fit, s.azimuth_deg, tm, out["cyclic fit"])


def _fit_check(fit: object, azimuth_deg: F64, truth: F64, checks: Checks) -> None:
    from flapscope.analysis.cyclic import SineFit

    assert isinstance(fit, SineFit)
    t = fit_cyclic_sine(azimuth_deg, truth)
    checks.add(np.array(fit.amplitude_mm), np.array(_nan(fit.amplitude_u95_mm)), np.array(t.amplitude_mm))
    dphi = (fit.phase_deg - t.phase_deg + 180.0) % 360.0 - 180.0
    checks.add(np.array(dphi), np.array(_nan(fit.phase_u95_deg)), np.array(0.0))
    checks.add(np.array(fit.offset_mm), np.array(_nan(fit.offset_u95_mm)), np.array(t.offset_mm))


@dataclass(frozen=True)
class SeedRun:
    """One seed's checks per quantity, its calibration and results (for figures)."""

    seed: int
    checks: dict[str, Checks]
    calibration: Calibration
    results: dict[str, SessionResult]
    cyclic: CyclicResults


def run_seed(
    seed: int,
    config: CoverageConfig = CoverageConfig(),
    *,
    simulator: FrameSimulator | None = None,
) -> tuple[SeedRun, FrameSimulator]:
    """One seed of the coverage campaign (module docstring); the simulator, to reuse its cache."""
    rig = coverage_rig(seed, config)
    sim = FrameSimulator(rig) if simulator is None else simulator.with_rig(rig)
    rng = np.random.default_rng(seed)
    calibration = simulated_calibration(
        rig, pairs=config.calibration_pairs, noise_px=config.corner_noise_px, rng=rng
    )
    stereo = StereoRig.from_calibration(calibration)
    n_az = rig.rotor.azimuths_per_rev
    measured = {}
    for s in rig.states:
        picks = rng.choice(config.revolutions * n_az, size=config.dropped, replace=False)
        drop = [(int(i) // n_az, int(i) % n_az) for i in picks]
        measured[s.label] = sim.frames(
            s, config.revolutions, stereo=stereo, sigma_px=config.sigma_px, rng=rng, drop=drop
        )
    campaign = rig.campaign
    ref = reference_result(
        campaign, session_of(rig, rig.reference), measured[rig.reference.label], rig=stereo
    )
    results: dict[str, SessionResult] = {}
    for s in rig.states:
        if s.role == "reference":
            continue
        results[s.label] = session_result(
            campaign, session_of(rig, s), measured[s.label], ref, rig=stereo, n_boot=0, paper_fit=False
        )
    cyclic = cyclic_deltas(campaign, [(session_of(rig, rig.state(k)), v) for k, v in results.items()])
    checks = {q: Checks() for q in QUANTITIES}
    for label, res in results.items():
        _session_checks(rig, rig.state(label), res, checks)
    _cyclic_checks(rig, cyclic, checks)
    return SeedRun(seed, checks, calibration, results, cyclic), sim


__all__ = ["QUANTITIES", "Checks", "CoverageConfig", "SeedRun", "coverage_rig", "run_seed"]
