"""The cost of measuring every blade in one pass, against one blade (the baseline, same run).

Frames of the paper rig (2048 x 2048, the paper's 17 markers) with one blade marked and with
all four marked (69 markers, their lines grouped and matched line to line): per-frame
measurement time on one core, in memory (no PNG decoding), over the same azimuths of the 8 deg
state; then the blade comparison (track, cone, tip-path plane with its U95 revolution by
revolution) of four blades over 100 synthetic revolutions of flap samples. Prints figures only.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from flapscope.analysis.modes import fit_modes
from flapscope.analysis.track import BladeInput, RotorGeometry, rotor_comparison
from flapscope.pipeline.frames import Measurer, measure_scene
from flapscope.rotor.flap import FlapSamples, FlapTable
from flapscope.synth.config import BladesConfig
from flapscope.synth.rig import SyntheticRig

AZIMUTHS = (0, 2, 5, 7, 11, 13, 16)


def _measure(rig: SyntheticRig) -> tuple[float, float]:
    ref = [rig.render_frame(rig.reference, 0, a) for a in (0, 4, 9, 13)]
    scene = measure_scene(rig.campaign, rig.calibration, [(f.left, f.right) for f in ref], where="bench")
    m = Measurer(rig.campaign, rig.calibration, scene)
    state = next(s for s in rig.states if s.label == "750rpm-col8")
    frames = [rig.render_frame(state, 0, a, glints=1) for a in AZIMUTHS]
    m.measure(frames[0].left, frames[0].right, revolution=0, azimuth_index=AZIMUTHS[0])  # warm up
    t0 = time.perf_counter()
    points = 0
    for a, f in zip(AZIMUTHS, frames, strict=True):
        points += m.measure(f.left, f.right, revolution=0, azimuth_index=a).n_points
    wall = time.perf_counter() - t0
    return wall / len(frames), points / len(frames)


def _samples(blade: int, revolutions: int, rng: np.random.Generator) -> tuple[FlapTable, FlapSamples]:
    radii = 600.0 + 90.0 * np.arange(17)
    rows = [(rev, az, j) for rev in range(revolutions) for az in range(18) for j in range(17)]
    rev = np.array([r[0] for r in rows])
    az = np.array([r[1] for r in rows])
    j = np.array([r[2] for r in rows])
    x = (radii[j] - 150.0) / 1950.0
    psi = np.radians(az * 20.0 + blade * 90.0)
    flap = (40.0 + blade + 3.0 * np.cos(psi)) * x + rng.normal(0.0, 0.5, rev.size)
    samples = FlapSamples(rev, az, j + 1 + 17 * blade, radii[j], flap, np.ones(rev.size, dtype=bool))
    keys = sorted({(int(a), int(m)) for a, m in zip(az, j, strict=True)})
    mean = {k: float(flap[(az == k[0]) & (j == k[1])].mean()) for k in keys}
    table = FlapTable(
        np.array([k[0] for k in keys]), np.array([k[0] * 20.0 for k in keys]), np.array([k[1] + 1 + 17 * blade for k in keys]),
        radii[[k[1] for k in keys]], radii[[k[1] for k in keys]] / 2100.0, np.array([mean[k] for k in keys]),
        np.full(len(keys), 0.5), np.full(len(keys), revolutions), np.zeros(len(keys), dtype=np.int64),
        np.full(len(keys), 0.5 / np.sqrt(revolutions)), None, 2100.0,
    )  # fmt: skip
    return table, samples


def main() -> None:
    cv2.setNumThreads(1)
    print("measuring one frame, paper rig 2048 x 2048, one core (under the machine's load):")
    print(f"{'marked blades':>14} {'ms a frame':>11} {'points':>7}")
    base = None
    for marked in (1, 4):
        rig = SyntheticRig.from_preset("paper", blades=BladesConfig(marked=marked))
        per, points = _measure(rig)
        base = base or per
        print(
            f"{marked:>14} {1e3 * per:>11.1f} {points:>7.0f}   x{per / base:.2f} the one-blade frame",
            flush=True,
        )
    rng = np.random.default_rng(0)
    geo = RotorGeometry(2100.0, 150.0, 4, 18)
    inputs = []
    for b in range(4):
        table, samples = _samples(b, 100, rng)
        inputs.append(BladeInput(b, fit_modes(table, hinge_offset_mm=150.0, n_boot=0), samples))
    t0 = time.perf_counter()
    c = rotor_comparison(inputs, geo, station_r_mm=1995.0)
    wall = time.perf_counter() - t0
    print(f"blade comparison, 4 blades x 18 azimuths x 100 revolutions: {wall:.2f} s ({c.revolutions} revolutions,"
          f" {len(c.values)} values with U95)")  # fmt: skip


if __name__ == "__main__":
    main()
