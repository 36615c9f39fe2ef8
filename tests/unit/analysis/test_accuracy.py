"""Accuracy figures: the paper's Table 3 reproduced row by row, and its "RMS" row checked."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flapscope.analysis.accuracy import (
    PAPER_TABLE3,
    PAPER_TABLE3_PRINTED_RMS,
    flap_angle_deg,
    flap_rms_error,
    rms,
    summarise_errors,
    table3_report,
)
from flapscope.rotor.errors import FitError

ERRORS = np.array([row[1] for row in PAPER_TABLE3])
ANGLES = np.array([row[2] for row in PAPER_TABLE3])


@pytest.mark.parametrize(("collective", "dh", "printed"), PAPER_TABLE3)
def test_every_row_of_table_3_is_reproduced(collective: float, dh: float, printed: float) -> None:
    # L = 2100 - 150 = 1950 mm; e.g. 3.058 mm -> 0.0899 deg, printed 0.090.
    phi = float(flap_angle_deg(dh))
    assert round(phi, 3) == pytest.approx(printed, abs=1e-12), (collective, phi)
    # The stable form equals the paper's arccos form of its equation 19.
    length = 1950.0
    assert phi == pytest.approx(np.degrees(np.arccos((2 * length**2 - dh**2) / (2 * length**2))), abs=1e-9)


def test_papers_rms_row_is_not_the_rms_of_its_rows() -> None:
    s = summarise_errors(ERRORS, base_index=1)
    # True figures of the ten rows: RMS 1.397 mm (1.473 mm without the 1 deg base row,
    # zero by construction); flap angle 0.041 deg (0.043 deg). The printed 0.983 mm is
    # neither that nor the mean |error| (0.993 mm) nor the mean (0.035 mm).
    assert s.rms_mm == pytest.approx(1.3971, abs=5e-5)
    assert s.rms_excl_base_mm == pytest.approx(1.4727, abs=5e-5)
    assert s.mean_abs_mm == pytest.approx(0.9931, abs=5e-5)
    assert s.mean_mm == pytest.approx(0.0353, abs=5e-5)
    assert s.rms_angle_deg == pytest.approx(0.04105, abs=5e-5)
    assert s.rms_angle_excl_base_deg == pytest.approx(0.04327, abs=5e-5)
    printed_mm, printed_deg = PAPER_TABLE3_PRINTED_RMS
    for value in (s.rms_mm, s.rms_excl_base_mm, s.mean_abs_mm, abs(s.mean_mm)):
        assert abs(value - printed_mm) > 0.009
    assert rms(ANGLES) == pytest.approx(0.0412, abs=5e-5)  # of the printed angle column
    assert abs(rms(ANGLES) - printed_deg) > 0.01
    assert s.max_abs_mm == 3.058
    json.dumps(s.to_dict(), allow_nan=False)


def test_report_compares_like_table_3() -> None:
    # A reference tip-flap series and a measured one that differs by the paper's errors
    # and by an arbitrary zero (a different reference height): the report works relative
    # to the 1 deg state, so the zero drops out and the rows come back.
    collective = [row[0] for row in PAPER_TABLE3]
    reference = 25.955 + 12.9 * np.array(collective)
    measured = reference + ERRORS + 7.5
    rep = table3_report(collective, measured, reference, base_collective_deg=1.0)
    assert [r.collective_deg for r in rep.rows] == collective
    assert np.allclose([r.error_mm for r in rep.rows], ERRORS, atol=1e-12)
    assert [round(r.angle_error_deg, 3) for r in rep.rows] == pytest.approx(list(ANGLES), abs=1e-12)
    assert rep.summary.rms_mm == pytest.approx(1.3971, abs=5e-5)
    assert rep.rows[1].measured_rel_mm == 0.0 and rep.rows[1].reference_rel_mm == 0.0
    json.dumps(rep.to_dict(), allow_nan=False)
    with pytest.raises(ValueError, match="exactly once"):
        table3_report(collective, measured, reference, base_collective_deg=1.5)


def test_helpers_refuse_bad_input() -> None:
    assert flap_rms_error([1.0, 2.0, 3.0], [1.0, 2.0, 4.0]) == pytest.approx(np.sqrt(1 / 3))
    with pytest.raises(ValueError, match="differ in shape"):
        flap_rms_error([1.0, 2.0], [1.0])
    with pytest.raises(FitError, match="too_few_points"):
        rms([])
    with pytest.raises(ValueError, match="at most 2 L"):
        flap_angle_deg(4000.0)
