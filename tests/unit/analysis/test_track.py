"""The blade comparisons' arithmetic on exact inputs: track, split, angles, tip-path plane, U95."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapscope.analysis.track import RotorGeometry, compare_blades, paper_angle_deg
from flapscope.analysis.u95 import expanded_u95, student_k95, within_noise
from flapscope.rotor.periodic import fit_periodic, flap_harmonics

GEO = RotorGeometry(2100.0, 150.0, 4, 18)  # 4 blades, 18 azimuths: blades 1 and 3 between triggers
R_S = 1995.0
LEVER = R_S - 150.0


def _h(blade: int, psi_deg: float) -> float:
    """A blade's station flap: its own cone, a common 1/rev and 2/rev, and a 1/rev of its own."""
    p = math.radians(psi_deg)
    return 100.0 + 3.0 * blade + 8.0 * math.cos(p - 0.3) + 1.5 * math.cos(2 * p) + 0.4 * blade * math.sin(p)


def _inputs() -> tuple[dict[int, dict[int, float]], dict[int, dict[int, float]]]:
    flap = {b: {i: _h(b, GEO.blade_psi(i, b)) for i in range(18)} for b in range(4)}
    lag = {b: {i: -0.5 - 0.01 * b for i in range(18)} for b in range(4)}
    return flap, lag


def test_interpolation_reads_a_blade_between_the_triggers() -> None:
    psi = [GEO.blade_psi(i, 1) for i in range(18)]  # 90, 110, ... deg: off the 0, 20, ... grid
    fit = fit_periodic(psi, [_h(1, p) for p in psi], per_rev=18)
    assert fit.rms < 1e-9
    for q in (0.0, 10.0, 35.0, 200.0):
        assert float(fit.evaluate(q)) == pytest.approx(_h(1, q), abs=1e-9)


def test_track_split_angles_and_tip_path_plane() -> None:
    flap, lag = _inputs()
    v, interp = compare_blades(flap, lag, GEO, station_r_mm=R_S, reference_blade=None)
    for j in range(18):
        psi = GEO.psi(j)
        mean = np.mean([_h(b, psi) for b in range(4)])
        for b in range(4):
            assert v[("tip", j, b)] == pytest.approx(_h(b, psi), abs=1e-8)
            assert v[("track", j, b)] == pytest.approx(_h(b, psi) - mean, abs=1e-8)
            assert interp[("tip", j, b)] == (b % 2 == 1)  # 90 and 270 deg are 4.5 and 13.5 steps
    # The mean split round the disk: the cones' 3 mm steps about their mean (the 1/rev of its
    # own averages out).
    assert [v[("split_mean", b)] for b in range(4)] == pytest.approx([-4.5, -1.5, 1.5, 4.5], abs=1e-9)
    # Harmonics of the split: k = 0 the mean, k = 1 the blade's own 1/rev (0.4 b mm of sine).
    assert v[("hs", 3, 1)] == pytest.approx(1.2 - 0.6, abs=1e-9)  # 0.4 * 3 minus the blades' mean 0.6
    # Flap angles about the hinge: the exact atan2 series of each blade, and of all together.
    for b in range(4):
        psi = [GEO.blade_psi(i, b) for i in range(18)]
        want = flap_harmonics(psi, [math.degrees(math.atan2(_h(b, p), LEVER)) for p in psi], per_rev=18)
        assert v[("cone", b)] == pytest.approx(want.offset, abs=1e-12)
        assert (v[("b1c", b)], v[("b1s", b)]) == pytest.approx(want.harmonic(1), abs=1e-12)
    assert v[("tpp_cone",)] == pytest.approx(np.mean([v[("cone", b)] for b in range(4)]), abs=1e-9)
    assert v[("tpp_1c",)] == pytest.approx(np.mean([v[("b1c", b)] for b in range(4)]), abs=1e-9)
    assert v[("lag_split_mean", 0)] == pytest.approx(0.015, abs=1e-12)
    # Against blade 2 instead of the mean.
    v2, _ = compare_blades(flap, lag, GEO, station_r_mm=R_S, reference_blade=2)
    assert [v2[("split_mean", b)] for b in range(4)] == pytest.approx([-6.0, -3.0, 0.0, 3.0], abs=1e-9)


def test_u95_is_students_t_over_revolutions() -> None:
    assert student_k95(1) == pytest.approx(12.7062, abs=1e-4)
    assert student_k95(99) == pytest.approx(1.9842, abs=1e-4)
    # Two revolutions 2 apart: s = sqrt(2), u = 1, U95 = t(0.975, 1).
    assert expanded_u95([1.0, 3.0]) == pytest.approx(12.7062, abs=1e-4)
    assert expanded_u95([1.0]) is None
    assert (
        within_noise(2.0, 2.5) is True
        and within_noise(-3.0, 2.5) is False
        and within_noise(1.0, None) is None
    )
    # With a type B the two combine (Welch-Satterthwaite): u_c = sqrt(2), dof = u_c^4 / (u_A^4 / 1) = 4.
    assert expanded_u95([1.0, 3.0], type_b=1.0) == pytest.approx(student_k95(4) * math.sqrt(2.0), abs=1e-12)


def test_the_papers_conversion_signed() -> None:
    assert paper_angle_deg(3.058, 1950.0) == pytest.approx(0.0899, abs=1e-4)  # its Table 3 row
    assert paper_angle_deg(-3.058, 1950.0) == pytest.approx(-0.0899, abs=1e-4)
    assert paper_angle_deg(None, 1950.0) is None
