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
  against the model's; ``cyclic fit``: d3 of both against the fit of the true deltas, d0 and
  d2 where the true d0 is at least 4 of its standard uncertainties;
- ``mode station``: the mode fits' flap at r/R = 0.3, 0.5, 0.7, 0.9 against the model's.

Estimates whose uncertainty is unknown (one revolution) are counted apart, never as held.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from flapscope.analysis.cyclic import SineFit, fit_cyclic_sine
from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.analysis.harmonics import fit_harmonics
from flapscope.formats import Calibration
from flapscope.pipeline import cyclic_deltas, reference_result, session_result
from flapscope.pipeline.frames import FramePoints
from flapscope.pipeline.session import SessionResult
from flapscope.synth.config import State, preset
from flapscope.synth.measured import FrameSimulator, session_of, simulated_calibration
from flapscope.synth.rig import SyntheticRig
from flapscope.uncertainty import CALIBRATION as CALIBRATION_SOURCE
from flapscope.vision.calibration_uncertainty import parameter_vector, with_parameters
from flapscope.vision.measure import StereoRig

F64 = NDArray[np.float64]
T = TypeVar("T")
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


_TRUTH: dict[tuple[object, ...], object] = {}


def _cached(key: tuple[object, ...], make: Callable[[], T]) -> T:
    """The model's truth does not depend on the seed (only on the configuration): keep it."""
    if key not in _TRUTH:
        _TRUTH[key] = make()
    return _TRUTH[key]  # type: ignore[return-value]


def _true_at_radius(rig: SyntheticRig, state: State, az: int, x: float) -> float:
    """The model flap at in-plane r/R = x of the state's blade (the mode fits' abscissa)."""
    key = ("radius", repr(rig.rotor), repr(rig.flap), state.label, az, x)
    return _cached(key, lambda: _solve_at_radius(rig, state, az, x))


def _solve_at_radius(rig: SyntheticRig, state: State, az: int, x: float) -> float:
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
    key = ("law", repr(rig.rotor), repr(rig.flap), state.label, marker_index)
    return _cached(key, lambda: _fit_true_law(rig, state, marker_index))


def _fit_true_law(rig: SyntheticRig, state: State, marker_index: int) -> F64:
    m = rig.rotor.azimuths_per_rev
    h = np.array([rig.true_flap_mm(state, az)[marker_index] for az in range(m)])
    psi = np.array([rig.rotor.azimuth_deg(az) for az in range(m)])
    fit = fit_harmonics(psi, h, azimuths_per_rev=m, min_dof=0)
    return np.array([v for hh in fit.harmonics for v in (hh.a_cos_mm, hh.b_sin_mm)])


def session_checks(rig: SyntheticRig, state: State, result: SessionResult, out: dict[str, Checks]) -> None:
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


def cyclic_checks(rig: SyntheticRig, cyclic: CyclicResults, out: dict[str, Checks]) -> None:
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


def _fit_check(fit: SineFit, azimuth_deg: F64, truth: F64, checks: Checks) -> None:
    """d3 always; d0 and d2 where the true d0 is at least 4 of its standard uncertainties (as
    for the harmonics: a first-order interval means nothing for an amplitude in the noise)."""
    t = fit_cyclic_sine(azimuth_deg, truth)
    checks.add(np.array(fit.offset_mm), np.array(_nan(fit.offset_u95_mm)), np.array(t.offset_mm))
    if fit.errors is None:
        return
    u = fit.errors.budget().u
    if not t.amplitude_mm >= 4.0 * float(np.hypot(u[0], u[1]) / np.sqrt(2.0)):
        return
    checks.add(np.array(fit.amplitude_mm), np.array(_nan(fit.amplitude_u95_mm)), np.array(t.amplitude_mm))
    dphi = (fit.phase_deg - t.phase_deg + 180.0) % 360.0 - 180.0
    checks.add(np.array(dphi), np.array(_nan(fit.phase_u95_deg)), np.array(0.0))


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
        session_checks(rig, rig.state(label), res, checks)
    cyclic_checks(rig, cyclic, checks)
    return SeedRun(seed, checks, calibration, results, cyclic), sim


_POOL: dict[str, FrameSimulator] = {}


def _seed_checks(args: tuple[int, CoverageConfig]) -> dict[str, Checks]:
    seed, config = args
    run, sim = run_seed(seed, config, simulator=_POOL.get("sim"))
    _POOL["sim"] = sim
    return run.checks


def run_seeds(
    seeds: Iterable[int], config: CoverageConfig = CoverageConfig(), *, workers: int = 1
) -> dict[str, Checks]:
    """Every quantity's checks over ``seeds``, in ``workers`` processes (each with one BLAS thread:
    the fits are small, and threads would only fight over the cores)."""
    total = {q: Checks() for q in QUANTITIES}
    jobs = [(int(s), config) for s in seeds]
    if workers <= 1:
        parts = map(_seed_checks, jobs)
        for checks in parts:
            for q in QUANTITIES:
                total[q].extend(checks[q])
        return total
    env = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})  # inherited by the spawned workers
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            for checks in pool.map(_seed_checks, jobs):
                for q in QUANTITIES:
                    total[q].extend(checks[q])
    finally:
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return total


_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class CalibrationCheck:
    """The calibration's part of the budget, linear against Monte Carlo (:func:`calibration_check`).

    u_flap, sd_flap (rows,): one measurement session's flap, linear u_B and the Monte Carlo
    standard deviation; u_delta, sd_delta (azimuths,): the same for the cyclic deltas at r/R;
    sd_point (points,): the Monte Carlo standard deviation of each point's rig-frame depth, and
    sigma_z_calib (points,) the points' own calibration sigma along the shaft (what cancels).
    """

    u_flap: F64
    sd_flap: F64
    u_delta: F64
    sd_delta: F64
    sd_point: F64
    sigma_z_calib: F64


def _campaign_results(
    rig: SyntheticRig, frames: dict[str, list[FramePoints]], stereo: StereoRig
) -> tuple[dict[str, SessionResult], CyclicResults]:
    ref = reference_result(
        rig.campaign, session_of(rig, rig.reference), frames[rig.reference.label], rig=stereo
    )
    res = {
        s.label: session_result(
            rig.campaign, session_of(rig, s), frames[s.label], ref, rig=stereo, n_boot=0, paper_fit=False
        )
        for s in rig.states
        if s.role != "reference"
    }
    return res, cyclic_deltas(rig.campaign, [(session_of(rig, rig.state(k)), v) for k, v in res.items()])


_MC: dict[str, object] = {}


def _mc_init(rig: SyntheticRig, frames: dict[str, list[FramePoints]], label: str) -> None:
    _MC.update(rig=rig, frames=frames, label=label)


def _mc_draw(calibration: Calibration) -> tuple[F64, F64, F64]:
    rig, frames, label = _MC["rig"], _MC["frames"], _MC["label"]
    assert isinstance(rig, SyntheticRig) and isinstance(frames, dict) and isinstance(label, str)
    res, cyc = _campaign_results(rig, frames, StereoRig.from_calibration(calibration))
    deltas = cyc.results[0].deltas
    assert deltas is not None
    return res[label].flap.table.flap_mm, deltas.delta_mm, res[label].points.xyz_rig_mm[:, 2]


def calibration_check(
    seed: int, config: CoverageConfig, *, draws: int, workers: int = 1, label: str = LABELS[1]
) -> CalibrationCheck:
    """One seed's campaign (``config``, its calibration solved with its covariance), its
    calibration part propagated linearly, and ``draws`` calibrations from N(p, Sigma_p), the
    pipeline run again for each on the same centres (labelling, the perspective-bias
    correction and triangulation with the drawn calibration, the hub frame, flap, the modes,
    the deltas), in ``workers`` processes."""
    rig = coverage_rig(seed, config)
    rng = np.random.default_rng(seed)
    cal = simulated_calibration(rig, pairs=config.calibration_pairs, noise_px=config.corner_noise_px, rng=rng)
    assert cal.covariance is not None
    stereo = StereoRig.from_calibration(cal)
    sim = FrameSimulator(rig)
    frames = {
        s.label: sim.frames(s, config.revolutions, stereo=stereo, sigma_px=config.sigma_px, rng=rng)
        for s in rig.states
    }
    res0, cyc0 = _campaign_results(rig, frames, stereo)
    delta0 = cyc0.results[0].deltas
    assert delta0 is not None and delta0.errors is not None
    names = cal.covariance.parameters
    p0 = parameter_vector(cal, names)
    chol = np.linalg.cholesky(cal.covariance.array)
    drawn = [
        with_parameters(cal, dict(zip(names, p0 + chol @ rng.standard_normal(len(names)), strict=True)))
        for _ in range(draws)
    ]
    if workers <= 1:
        _mc_init(rig, frames, label)
        out = [_mc_draw(c) for c in drawn]
    else:
        env = {k: os.environ.get(k) for k in _THREAD_VARS}
        os.environ.update({k: "1" for k in _THREAD_VARS})
        try:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                workers, mp_context=ctx, initializer=_mc_init, initargs=(rig, frames, label)
            ) as pool:
                out = list(pool.map(_mc_draw, drawn))
        finally:
            for k, v in env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    sigma_z = res0[label].points.sigma_z_calib_mm
    assert sigma_z is not None
    return CalibrationCheck(
        u_flap=res0[label].flap.table.budget().by_source[CALIBRATION_SOURCE],
        sd_flap=np.std(np.array([o[0] for o in out]), axis=0, ddof=1),
        u_delta=delta0.errors.budget().by_source[CALIBRATION_SOURCE],
        sd_delta=np.std(np.array([o[1] for o in out]), axis=0, ddof=1),
        sd_point=np.std(np.array([o[2] for o in out]), axis=0, ddof=1),
        sigma_z_calib=sigma_z,
    )


__all__ = [
    "QUANTITIES",
    "CalibrationCheck",
    "Checks",
    "CoverageConfig",
    "SeedRun",
    "calibration_check",
    "coverage_rig",
    "cyclic_checks",
    "run_seed",
    "run_seeds",
    "session_checks",
]
