"""A - B with combined U95 (flapscope.analysis.compare) against the synthetic rig's truth.

Sessions of the small rig measured without rendering (flapscope.synth.coverage.run_seed: 9
markers, 4 revolutions, each seed its own calibration). Three checks, each against what is
known to be true:

- a session against itself: every difference 0 with uncertainty 0 (everything is shared);
- two sessions of one campaign (4 deg, and the same with 1 deg cyclic): they share the
  reference and the calibration, which cancel, so the flap difference's U95 is below the
  root sum of squares of the two flaps' U95; the cyclic state's 1/rev response (up to
  about 8 mm at the tip) is beyond the noise at the outer markers, and the differences hold
  the true difference of the model as often as a 95 % interval should;
- the same state in two campaigns (seeds): the truth difference is 0, nothing is shared, and
  about 5 % of the differences are beyond the noise (three pairs of seeds: 2.5-10 %).
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.analysis.compare import compare_results
from flapscope.synth.coverage import CoverageConfig, coverage_rig, run_seed

CONFIG = CoverageConfig(markers=9, revolutions=4, dropped=1)
BASE, CYC = "750rpm-col4-down", "750rpm-col4-down-cyc1.0"


@pytest.fixture(scope="module")
def runs() -> dict:
    out = {}
    sim = None
    for seed in range(6):
        run, sim = run_seed(100 + seed, CONFIG, simulator=sim)
        out[seed] = run
    return out


def test_a_session_against_itself_differs_by_nothing(runs: dict) -> None:
    r = runs[0].results[BASE]
    c = compare_results("a", "a", flap=(r.flap.table, r.flap.table), laws=(r.laws, r.laws))
    rows = [*c.flap, *c.harmonics]
    assert rows and all(x["diff"] == 0.0 and x["u"] == 0.0 and x["beyond_noise"] is False for x in rows)
    assert set(c.shared) == {"scatter", "reference", "calibration"}


def test_two_sessions_of_one_campaign_share_their_reference_and_calibration(runs: dict) -> None:
    run = runs[0]
    a, b = run.results[CYC], run.results[BASE]
    c = compare_results("cyc", "base", flap=(a.flap.table, b.flap.table), laws=(a.laws, b.laws))
    assert set(c.shared) == {"reference", "calibration"}
    ua, ub = a.flap.table.budget().u95, b.flap.table.budget().u95
    u95 = np.array([x["u95"] for x in c.flap])
    assert np.all(u95 < np.hypot(ua, ub))  # the reference's part cancels
    # 1 deg of cyclic: the blade's 1/rev changes by up to about 8 mm at the tip.
    outer = [x for x in c.flap if x["marker_id"] == 9]
    assert sum(x["beyond_noise"] for x in outer) >= 12
    held, n = 0, 0
    for seed, run in runs.items():
        rig = coverage_rig(100 + seed, CONFIG)
        cyc, base = rig.state(CYC), rig.state(BASE)
        comp = compare_results(
            "cyc", "base", flap=(run.results[CYC].flap.table, run.results[BASE].flap.table)
        )
        for x in comp.flap:
            truth = (
                rig.true_flap_mm(cyc, x["azimuth_index"])[x["marker_id"] - 1]
                - rig.true_flap_mm(base, x["azimuth_index"])[x["marker_id"] - 1]
            )
            if x["u95"] is not None:
                n += 1
                held += abs(x["diff"] - truth) <= x["u95"]
    print(f"\nA - B holds the true difference {held / n:.3f} of the time ({n} differences, 6 campaigns)")
    assert 0.90 <= held / n <= 0.99


def test_the_same_state_in_two_campaigns_differs_within_the_noise(runs: dict) -> None:
    beyond, n = 0, 0
    for seed in range(0, 6, 2):
        a, b = runs[seed].results[BASE], runs[seed + 1].results[BASE]
        c = compare_results("a", "b", flap=(a.flap.table, b.flap.table), laws=(a.laws, b.laws))
        assert c.shared == ()
        rows = [x for x in c.flap if x["beyond_noise"] is not None]
        n += len(rows)
        beyond += sum(x["beyond_noise"] for x in rows)
        d = c.to_dict()
        assert d["counts"]["flap"]["compared"] == len(c.flap)
        assert {x["quantity"] for x in c.harmonics} == {"a_cos_mm", "b_sin_mm", "amplitude_mm", "phase_deg"}
    print(f"\nsame state, two campaigns: {beyond / n:.3f} of {n} flap differences beyond the noise")
    assert 0.025 <= beyond / n <= 0.10
