"""`flapscope process` against the decode rate, PNG and uncompressed TIFF, 1 and 2 workers; the
paper's 27 000-pair campaign extrapolated from a sample; the platform's workers beside it.

The sample is the paper campaign (15 states of Table 1, 2048 x 2048, 8-bit) at
FLAPSCOPE_BENCH_REVOLUTIONS revolutions (default 3: 810 pairs), rendered once into var/bench/
and copied once as uncompressed TIFF (the same pixels), with the rig's true calibration so
that processing, not the calibration solve, is timed. In one run, for each format and worker
count: the decode-only rate (every frame read and decoded by the same pool, every pixel read
once, nothing measured) beside `flapscope process`'s rate, and their ratio. Wall time is what
a user waits; CPU time (every process, children included) is what the work costs, and is
what to compare when the machine is shared: the load average is printed with each row.

Then the 27 000 pairs (15 states x 100 revolutions x 18 azimuths) from uncompressed TIFF on
this machine's cores, extrapolated and said so: stage 1's CPU a pair measured in the
sample's run, stage 2 measured at full size (the sample's measured frames repeated to 100
revolutions), spread over the cores with only the last fit alone. FLAPSCOPE_BENCH_PLATFORM=0
leaves out the platform's part (bench/_platform.py).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from bench import _campaigns, _rates

FULL_SESSIONS = 15
FULL_REVOLUTIONS = 100
AZIMUTHS = 18


def _row(fmt: str, workers: int, dec: _rates.Run, proc: _rates.Run, load: str) -> None:
    print(
        f"{fmt:>5} {workers:>7} {dec.rate:>10.1f} {proc.rate:>10.1f} {proc.rate / dec.rate:>6.0%}"
        f" {dec.cpu_ms:>9.1f} {proc.cpu_ms:>9.1f} {dec.cpu_ms / proc.cpu_ms:>8.0%}   {load}",
        flush=True,
    )


def _extrapolate(
    tiff_runs: dict[int, _rates.Run], tiff: Path, sessions: int, revs: int, costs: _rates.Costs
) -> None:
    cores = max(tiff_runs)
    run = tiff_runs[cores]
    scene_s, startup_s = _rates.fixed_costs(tiff, cores)
    ref_s, ses_s = costs.fits[revs]
    stage2_sample = ref_s + (sessions - 1) * ses_s
    stage1_ms = (run.cpu_s - stage2_sample - scene_s - startup_s) * 1e3 / run.pairs
    full_ref, full_ses = costs.fits[FULL_REVOLUTIONS]
    pairs = FULL_SESSIONS * FULL_REVOLUTIONS * AZIMUTHS
    stage2 = full_ref + (FULL_SESSIONS - 1) * full_ses
    cpu = pairs * stage1_ms / 1e3 + stage2
    # The scene is measured first, alone; then the pool never idles but for the last session's fit.
    wall = scene_s + startup_s / cores + (cpu - full_ses) / cores + full_ses
    print(
        f"\nthe paper's campaign, {pairs} pairs from uncompressed TIFF on {cores} cores "
        f"(EXTRAPOLATED from the {run.pairs}-pair sample, not run):"
    )
    print(
        f"  fixed: the scene {scene_s:.1f} s, the pool's start {startup_s:.1f} s CPU;"
        f" stage 1 {stage1_ms:.1f} ms CPU a pair (the sample's run without its fits and fixed costs)"
        f" x {pairs} = {pairs * stage1_ms / 1e3:.0f} s"
    )
    print(
        f"  stage 2 at {FULL_REVOLUTIONS} revolutions (measured): reference {full_ref:.1f} s,"
        f" a measurement session {full_ses:.1f} s; with {FULL_SESSIONS - 1} sessions {stage2:.0f} s CPU"
    )
    print(
        f"  {cpu:.0f} s CPU over {cores} cores, the pool idle only during the last fit:"
        f" {wall:.0f} s = {wall / 60:.1f} min, {pairs / wall:.0f} pairs/s on cores of our own"
    )
    print(
        f"  at the wall rate measured now ({run.rate:.1f} pairs/s, under the load above):"
        f" {pairs / run.rate / 60:.1f} min"
    )


def main() -> None:
    revs = _campaigns.revolutions()
    cores = os.cpu_count() or 1
    png = _campaigns.paper_png(revs)
    tiff = _campaigns.tiff_copy(png)
    pairs = _rates.pairs_of(png)
    sessions = len(list((png / "sessions").iterdir()))
    print(
        f"paper campaign sample: {sessions} states x {revs} revolutions = {pairs} pairs of 2048 x 2048,"
        f" {cores} cores, load {_rates.load()} at the start"
    )
    print("decode-only: the same pool reads and decodes every frame, nothing measured; CPU: all processes")
    print(
        f"{'fmt':>5} {'workers':>7} {'decode/s':>10} {'process/s':>10} {'ratio':>6}"
        f" {'dec ms':>9} {'proc ms':>9} {'cpu ratio':>8}   load (1, 5, 15 min)"
    )
    tiff_runs: dict[int, _rates.Run] = {}
    for fmt, campaign in (("PNG", png), ("TIFF", tiff)):
        for workers in sorted({1, cores}):
            dec = _rates.decode_only(campaign, workers)
            proc, _summary = _rates.process(campaign, workers)
            _row(fmt, workers, dec, proc, _rates.load())
            if fmt == "TIFF":
                tiff_runs[workers] = proc
    # Before the costs below, which hold two sessions' decoded frames in this process.
    peak = _rates.peak_mib()
    costs = _rates.costs(tiff, revolutions=(revs, FULL_REVOLUTIONS))
    print(
        f"\none core, TIFF: decode {costs.decode_ms:.1f} ms a pair (read, decode, every pixel once),"
        f" measure {costs.measure_ms:.1f} ms a pair with the frames in memory"
        f" ({1e3 / costs.measure_ms:.0f} pairs/s)"
    )
    _extrapolate(tiff_runs, tiff, sessions, revs, costs)
    print(
        f"peak resident memory of a process during the runs above: {peak:.0f} MiB (the bench's own, or a worker's)"
    )
    if os.environ.get("FLAPSCOPE_BENCH_PLATFORM", "1") != "0":
        from bench import _platform

        _platform.compare(tiff, _rates.load)
    print(f"load at the end: {_rates.load()}")


if __name__ == "__main__":
    main()
    sys.exit(0)
