"""Coverage of the uncertainty budget: how often each published 95 % interval holds the truth.

Prints, per quantity (flapscope.synth.coverage: flap, harmonic cos/sin, amplitude and phase,
cyclic deltas and their sine fits, mode values at stations): how many intervals, how many
unknown, the fraction that held the truth (the aim: 95 %, held to 93-97 % by
tests/unit/analysis/test_coverage.py), the median U95 and the median and RMS error against
the truth: U95 beside what the errors really were.

1. FLAPSCOPE_BENCH_SEEDS (50) seeds of the small rig measured without rendering (the product's
   calibration, matching, triangulation and everything after; centroids from the exact
   geometry plus noise), FLAPSCOPE_BENCH_MARKERS (17) markers, FLAPSCOPE_BENCH_REVOLUTIONS (4)
   revolutions a session, in two processes;
2. the calibration's part: linear against a Monte Carlo of 30 calibrations through the pipeline;
3. FLAPSCOPE_BENCH_RENDERED (0) seeds rendered for real (1024 x 1024, glints, under-exposed
   markers, a dropped frame a session), calibrated from their own rendered chessboard images and
   measured by the product's detector: what the un-rendered path leaves out. About a minute
   of rendering and a minute of measuring a seed on two cores.

Figures taken on a shared machine: the times are under others' load.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from flapscope.formats import read_campaign
from flapscope.formats.images import read_image
from flapscope.pipeline import Measurer, cyclic_deltas, reference_result, session_result, solve_calibration
from flapscope.process import campaign_scene
from flapscope.synth.campaign import write_campaign
from flapscope.synth.coverage import (
    QUANTITIES,
    Checks,
    CoverageConfig,
    calibration_check,
    coverage_rig,
    cyclic_checks,
    run_seeds,
    session_checks,
)


def _table(title: str, checks: dict[str, Checks]) -> None:
    print(title)
    print(
        f"  {'quantity':20s} {'n':>7s} {'unknown':>7s} {'coverage':>8s} {'U95 med':>9s} {'|err| med':>9s} {'err RMS':>8s}"
    )
    for q in QUANTITIES:
        c = checks[q]
        if not c.n:
            print(f"  {q:20s} {0:7d} {c.unknown:7d}")
            continue
        e, u = np.abs(np.array(c.error)), np.array(c.u95)
        print(
            f"  {q:20s} {c.n:7d} {c.unknown:7d} {c.coverage():8.3f} {np.median(u):9.4f} "
            f"{np.median(e):9.4f} {np.sqrt(np.mean(e**2)):8.4f}"
        )


def rendered_seed(seed: int, config: CoverageConfig, folder: Path) -> dict[str, Checks]:
    """One seed rendered, calibrated from its own images and measured by the product's detector."""
    rig = coverage_rig(seed, config)
    write_campaign(folder, preset="small", revolutions=config.revolutions, seed=seed, workers=2, rig=rig)
    cb = read_campaign(folder, check_files=False)
    calibration, _ = solve_calibration(cb.calibration, cb.calibration_bundle)  # type: ignore[arg-type]
    scene = campaign_scene(cb, calibration)
    measurer = Measurer(cb.campaign, calibration, scene)
    frames = {}
    for entry in cb.sessions:
        pts = []
        for f in entry.session.frames:
            try:
                left, right = read_image(entry.bundle, f.left), read_image(entry.bundle, f.right)
                pts.append(
                    measurer.measure(left, right, revolution=f.revolution, azimuth_index=f.azimuth_index)
                )
            except Exception as exc:  # a bad frame is skipped, as flapscope process does
                print(f"    skipped {f.left}: {exc}")
        frames[entry.session.label] = (entry.session, pts)
    ref_session, ref_frames = frames[rig.reference.label]
    ref = reference_result(cb.campaign, ref_session, ref_frames, rig=measurer.rig)
    results = {}
    for label, (session, pts) in frames.items():
        if label == rig.reference.label:
            continue
        results[label] = (
            session,
            session_result(cb.campaign, session, pts, ref, rig=measurer.rig, paper_fit=False),
        )
    checks = {q: Checks() for q in QUANTITIES}
    for label, (_, res) in results.items():
        session_checks(rig, rig.state(label), res, checks)
    cyclic_checks(rig, cyclic_deltas(cb.campaign, list(results.values())), checks)
    return checks


def main() -> None:
    seeds = int(os.environ.get("FLAPSCOPE_BENCH_SEEDS", "50"))
    markers = int(os.environ.get("FLAPSCOPE_BENCH_MARKERS", "17"))
    revolutions = int(os.environ.get("FLAPSCOPE_BENCH_REVOLUTIONS", "4"))
    rendered = int(os.environ.get("FLAPSCOPE_BENCH_RENDERED", "0"))
    config = CoverageConfig(markers=markers, revolutions=revolutions, dropped=1)

    t0 = time.perf_counter()
    checks = run_seeds(range(seeds), config, workers=2)
    _table(
        f"{seeds} seeds, {markers} markers, {revolutions} revolutions, measured without rendering "
        f"({time.perf_counter() - t0:.0f} s on 2 processes):",
        checks,
    )

    t0 = time.perf_counter()
    c = calibration_check(5, CoverageConfig(markers=markers, revolutions=2, dropped=0), draws=30, workers=2)
    ratio = c.sd_flap / c.u_flap
    print(
        f"\ncalibration part ({time.perf_counter() - t0:.0f} s): flap linear u_B median {np.median(c.u_flap):.4f} mm, "
        f"Monte Carlo (30 calibrations) {np.median(c.sd_flap):.4f} mm, ratio median {np.median(ratio):.3f} "
        f"(5-95 % {np.percentile(ratio, 5):.2f}-{np.percentile(ratio, 95):.2f}); cyclic deltas "
        f"{np.median(c.u_delta):.4f} against {np.median(c.sd_delta):.4f} mm; one point's depth moves "
        f"{np.median(c.sd_point):.3f} mm (its sigma_z_calib {np.median(c.sigma_z_calib):.3f} mm): "
        f"{np.median(c.sd_point) / np.median(c.sd_flap):.0f} times the flap's"
    )

    if rendered:
        total = {q: Checks() for q in QUANTITIES}
        t0 = time.perf_counter()
        root = Path(tempfile.mkdtemp(prefix="flapscope-coverage-"))
        try:
            for seed in range(rendered):
                part = rendered_seed(seed, config, root / f"seed{seed}")
                shutil.rmtree(root / f"seed{seed}")
                for q in QUANTITIES:
                    total[q].extend(part[q])
                print(f"  rendered seed {seed}: flap coverage {part['flap'].coverage():.3f}", flush=True)
        finally:
            shutil.rmtree(root, ignore_errors=True)
        _table(
            f"\n{rendered} seeds rendered at 1024 x 1024, calibrated from their own images, detected "
            f"({time.perf_counter() - t0:.0f} s):",
            total,
        )


if __name__ == "__main__":
    main()
