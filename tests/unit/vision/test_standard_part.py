"""The paper's Table 2 on the synthetic rig's true calibration (12 repeats a row, to stay quick),
and its angle check (a tilted plate with two markers, 50 repeats a tilt).

The paper measured 0.16 to 0.59 mm RMS error at 5 m with a real calibration. Rendered
images with the true calibration leave only the centre noise: the tolerances here are
what that noise allows (0.22 mm depth scatter at 0.02 px, see test_triangulate.py) with
a margin, and no repeat may fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.standard_part import (
    StandardPartSettings,
    angle_check,
    format_angle_table,
    format_table,
    standard_part_table,
)


@pytest.fixture(scope="module")
def table():  # type: ignore[no-untyped-def]
    rig = SyntheticRig.from_preset("paper", seed=0)
    return standard_part_table(rig.calibration, settings=StandardPartSettings(repeats=12), seed=1)


def test_every_row_within_tolerance(table) -> None:  # type: ignore[no-untyped-def]
    text = format_table(table)
    assert len(table) == 6, text
    for row in table:
        assert row.n == 12 and row.n_failed == 0, text
        assert abs(row.mean_mm - row.true_mm) < 0.15, text
        assert row.rms_error_mm < 0.25, text
        assert row.sd_mm < 0.2, text


def test_placements(table) -> None:  # type: ignore[no-untyped-def]
    """Across is exact; 45 deg is kept; along is tilted only as far as the disks need to separate."""
    by = {(r.placement, r.true_mm): r for r in table}
    assert by[("across", 90.0)].angle_deg == 90.0
    assert by[("45 deg", 500.0)].angle_deg == 45.0
    assert by[("along", 500.0)].angle_deg <= 10.0
    assert by[("along", 90.0)].angle_deg < 45.0
    assert by[("across", 500.0)].to_dict()["true_mm"] == 500.0


@pytest.fixture(scope="module")
def angles():  # type: ignore[no-untyped-def]
    rig = SyntheticRig.from_preset("paper", seed=0)
    return angle_check(rig.calibration, settings=StandardPartSettings(repeats=50), seed=2)


def test_angle_check_against_the_known_tilts(angles) -> None:  # type: ignore[no-untyped-def]
    """A 65 mm pair at 5 m, 0 to 10 deg of tilt, 50 repeats each. One shot scatters by about
    0.06 deg (centre noise); the mean is off by up to 0.09 deg, the detector's own sub-pixel
    bias (about 0.01 px in a disparity is 0.08 mm of depth, 0.07 deg over 65 mm), the same in
    every repeat of one placement. Tolerances: those with a margin."""
    text = format_angle_table(angles)
    assert [r.tilt_deg for r in angles] == [0.0, 2.0, 5.0, 10.0], text
    for r in angles:
        assert r.n == 50 and r.n_failed == 0, text
        assert r.error_deg == pytest.approx(r.mean_deg - r.tilt_deg), text
        assert abs(r.error_deg) < 0.12, text
        assert 0.02 < r.sd_deg < 0.1, text
        assert r.rms_error_deg < 0.15, text
        assert r.rms_error_deg == pytest.approx((r.error_deg**2 + r.sd_deg**2 * 49 / 50) ** 0.5, rel=1e-6)
    # The measured angle follows the tilt one for one.
    slope = np.polyfit([r.tilt_deg for r in angles], [r.mean_deg for r in angles], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.01), text
    assert angles[0].to_dict()["separation_mm"] == 65.0
