"""`flapscope process` on the paper preset: wall time, frames a second, peak memory.

Renders the paper campaign (15 states of Table 1, 2048 x 2048) at 10 revolutions once into
var/bench/ (kept for later runs; FLAPSCOPE_BENCH_REVOLUTIONS changes the count), then
processes it with one worker process (the baseline) and with every core, in this run.
Peak memory is the largest resident set of the parent and of any pool worker.
"""

from __future__ import annotations

import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from flapscope.process import process_campaign
from flapscope.synth.campaign import write_campaign


def _campaign(revolutions: int) -> Path:
    root = Path("var/bench") / f"paper-r{revolutions}"
    if (root / "campaign.json").is_file():
        return root
    if root.exists():
        shutil.rmtree(root)
    print(f"rendering the paper campaign at {revolutions} revolutions into {root} (once) ...", flush=True)
    t0 = time.perf_counter()
    write_campaign(root, preset="paper", revolutions=revolutions, seed=0, workers=None, progress=True)
    print(f"  rendered in {time.perf_counter() - t0:.0f} s", flush=True)
    return root


def _run(campaign: Path, workers: int) -> tuple[float, int, float]:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        summary = process_campaign(campaign, Path(out), workers=workers, progress=False)
        wall = time.perf_counter() - t0
    frames = sum(s["frames_used"] + len(s["frames_skipped"]) for s in summary["sessions"])
    # ru_maxrss is in KiB on Linux; children covers the pool's workers (the largest one).
    peak = max(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
    )
    return wall, frames, peak / 1024.0


def main() -> None:
    revolutions = int(os.environ.get("FLAPSCOPE_BENCH_REVOLUTIONS", "10"))
    campaign = _campaign(revolutions)
    cores = os.cpu_count() or 1
    print(f"flapscope process, paper preset, {revolutions} revolutions, {cores} cores")
    print(f"{'workers':>8} {'wall s':>8} {'pairs':>6} {'pairs/s':>8} {'peak MiB':>9}")
    for workers in sorted({1, cores}):
        wall, frames, peak = _run(campaign, workers)
        print(f"{workers:>8} {wall:>8.1f} {frames:>6} {frames / wall:>8.1f} {peak:>9.0f}", flush=True)
    print("rig rate for comparison: 225 pairs/s (750 r/min, 18 azimuths)")


if __name__ == "__main__":
    main()
    sys.exit(0)
