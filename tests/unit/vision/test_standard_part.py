"""The paper's Table 2 on the synthetic rig's true calibration (12 repeats a row, to stay quick).

The paper measured 0.16 to 0.59 mm RMS error at 5 m with a real calibration. Rendered
images with the true calibration leave only the centre noise: the tolerances here are
what that noise allows (0.22 mm depth scatter at 0.02 px, see test_triangulate.py) with
a margin, and no repeat may fail.
"""

from __future__ import annotations

import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.standard_part import StandardPartSettings, format_table, standard_part_table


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
