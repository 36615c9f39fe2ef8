"""The 95 % intervals hold the truth 93-97 % of the time: the uncertainty budget against the
synthetic rig's truth over 50 seeds (flapscope.synth.coverage, whose docstring says what is
compared with what).

Each seed is a whole campaign of the small preset's rig (its reference, 4 deg from below and
the same with 1 deg of cyclic; 4 revolutions a session, one frame of each dropped), measured
without rendering: marker centroids from the rig's exact geometry plus the detector's noise
(0.02 px), a calibration solved by the product's bundle adjustment from its 12 poses' corners
plus 0.04 px noise. So no calibration is reused: each seed's calibration error is its own,
and is part of what is covered (through its covariance, the type B part). What is left out
is the detector's behaviour on real pixels; bench/coverage.py --rendered measures that.
The blade has 9 markers over the small rig's span (17 take twice as long for the same
statistics: a seed's intervals are correlated through its revolutions, so seeds, not rows,
make the count). 50 seeds in two processes.

The truth: the model flap (the state's mean: the revolutions' own scatter is what type A
covers), its harmonics (the exact DFT over the 18 azimuths), the deltas of the model between
the cyclic state and its base, and the mode value at r/R from the model's shape. Band 93-97 %:
with about 50 seeds' worth of independent draws, a true 95 % lands within +-2 % (binomial,
two standard errors); outside it the budget is wrong, not unlucky. The cyclic sine fits'
figures are held to 93-98 %: each is a difference of two sessions' 3-dof scatter parts of
about equal size, where Welch-Satterthwaite (the GUM's rule, used throughout) is known to be
conservative, 96.3 % for Gaussian samples (test_uncertainty.py checks it), and they are few
independent draws (10 fits a seed, all of its revolutions).
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth.coverage import QUANTITIES, CoverageConfig, run_seeds

SEEDS = range(50)
CONFIG = CoverageConfig(markers=9, revolutions=4, dropped=1)
BAND = (0.93, 0.97)
BANDS = {q: BAND for q in QUANTITIES} | {"cyclic fit": (0.93, 0.98)}


@pytest.fixture(scope="module")
def checks() -> dict:
    return run_seeds(SEEDS, CONFIG, workers=2)


def test_the_95_percent_intervals_hold_the_truth_93_to_97_percent_of_the_time(checks: dict) -> None:
    lines = []
    for q in QUANTITIES:
        c = checks[q]
        e, u = np.abs(np.array(c.error)), np.array(c.u95)
        lines.append(
            f"{q:20s} n={c.n:6d} unknown={c.unknown:3d} coverage={c.coverage():.3f} "
            f"median U95={np.median(u):.4f} median |error|={np.median(e):.4f}"
        )
    print("\n" + "\n".join(lines))
    for q in QUANTITIES:
        c = checks[q]
        assert c.n >= 200, (q, c.n)
        assert c.unknown == 0, q  # 4 revolutions, one frame dropped: every uncertainty is known
        lo, hi = BANDS[q]
        assert lo <= c.coverage() <= hi, (q, c.coverage())


def test_the_intervals_are_no_wider_than_the_errors_need(checks: dict) -> None:
    # Coverage alone would pass intervals made wide where errors are large and narrow where
    # small at random; the error over U95 must also be spread as Student's t says: the
    # 50 % interval (U95 scaled to its median) holds about half of them.
    e, u = np.abs(np.array(checks["flap"].error)), np.array(checks["flap"].u95)
    ratio = e / u
    assert 0.20 < float(np.median(ratio)) < 0.30  # t(3-6): the median |t| / t95 is 0.22-0.27
