"""The calibration's part of the budget, propagated linearly, agrees with a Monte Carlo through
the whole pipeline, and most of a point's calibration error cancels in flap.

One campaign of the small rig (9 markers, 2 revolutions, no frame dropped) measured without
rendering (flapscope.synth.measured), its calibration solved with its covariance. Linear: each
point's sensitivity dX/dp L (L L' = Sigma_p) carried through the hub frame (its axis's turn,
by implicit differentiation of the joint fit), the reference subtraction, the mode fits and
the cyclic difference. Monte Carlo (flapscope.synth.coverage.calibration_check): 30
calibrations drawn from N(p, Sigma_p), and for each the pipeline run again on the same centres
(labelling, the perspective-bias correction and the triangulation with the drawn calibration,
the hub frame rebuilt, flap, modes, deltas), in two processes. With 30 draws a standard
deviation is known to +-13 % (one sigma): the median of the rows' ratios is held to +-15 %
(the deltas' to +-20 %: 18 of them), and 90 % of the rows to 0.6-1.4.
"""

from __future__ import annotations

import numpy as np

from flapscope.synth.coverage import CoverageConfig, calibration_check


def test_linear_calibration_part_agrees_with_a_monte_carlo_through_the_pipeline() -> None:
    c = calibration_check(5, CoverageConfig(markers=9, revolutions=2, dropped=0), draws=30, workers=2)
    ratio = c.sd_flap / c.u_flap
    print(
        f"\nflap's calibration part: linear median {np.median(c.u_flap):.4f} mm, Monte Carlo "
        f"{np.median(c.sd_flap):.4f} mm (ratio median {np.median(ratio):.3f}, 5-95 % "
        f"{np.percentile(ratio, 5):.2f}-{np.percentile(ratio, 95):.2f}); cyclic deltas linear "
        f"{np.median(c.u_delta):.4f}, Monte Carlo {np.median(c.sd_delta):.4f} mm; a point's depth "
        f"{np.median(c.sd_point):.3f} mm (sigma_z_calib {np.median(c.sigma_z_calib):.3f} mm)"
    )
    assert 0.85 < float(np.median(ratio)) < 1.15
    assert float(np.mean((ratio > 0.6) & (ratio < 1.4))) >= 0.9
    # The cyclic deltas at r/R = 0.7: the two sessions' parts cancel further.
    assert 0.8 < float(np.median(c.sd_delta / c.u_delta)) < 1.2
    assert float(np.median(c.u_delta)) < float(np.median(c.u_flap))
    # What cancels: a point's depth moves by about its sigma_z_calib, over 50 times flap's part.
    assert float(np.median(c.sd_point)) > 50.0 * float(np.median(c.sd_flap))
    assert 0.5 < float(np.median(c.sd_point)) / float(np.median(c.sigma_z_calib)) < 1.5
