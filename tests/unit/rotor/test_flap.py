"""Flap per azimuth and marker against the synthetic rig's truth.

Reference: 10 revolutions of the flat blade; measurement: 20 revolutions with a known
flap (coning, 1/rev flapping, elastic bending) on top. Each point has the rig's noise
(about 1 mm along hub Z), so one row's mean flap is uncertain by about
sqrt(1.16^2 / 20 + 1.16^2 / 10) = 0.45 mm (the 1.16 is the 2-sigma skipped mean's
inflation, see flapscope/rotor/stats.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats
from support.rotor_rig import Rig, reference_shape

from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FLAP_CSV_COLUMNS, FlapTable, compute_flap, flap_from_rig, reference_heights
from flapscope.rotor.hub import HubFrame, build_hub_frame
from flapscope.rotor.points import PointTable


def true_flap(r: np.ndarray, psi_deg: np.ndarray) -> np.ndarray:
    """Flap (mm): coning 2.3 deg, 1/rev flapping 0.15 deg, bending 8 mm at the tip; 0 at the hinge."""
    dr = r - 150.0
    p = np.radians(psi_deg)
    beta = np.radians(2.3 + 0.15 * np.cos(p) - 0.10 * np.sin(p))
    return dr * np.tan(beta) + 8.0 * (dr / 1950.0) ** 2


def measured_shape(r: np.ndarray, psi_deg: np.ndarray, rev: int) -> np.ndarray:
    return reference_shape(r, psi_deg, rev) + true_flap(r, psi_deg)


def _hub(rig: Rig, ref: PointTable) -> HubFrame:
    return build_hub_frame(
        ref,
        tip_radius_mm=rig.tip_radius_mm,
        hinge_offset_mm=rig.hinge_offset_mm,
        azimuths_per_rev=rig.azimuths_per_rev,
        azimuth0_deg=rig.azimuth0_deg,
        rotation="ccw",
    )


@pytest.fixture
def sessions(rig: Rig) -> tuple[HubFrame, PointTable, PointTable]:
    ref, _ = rig.session(revolutions=10, seed=21)
    meas, _ = rig.session(revolutions=20, seed=22, flap=measured_shape)
    return _hub(rig, ref), ref, meas


def test_flap_matches_truth_within_its_uncertainty(
    rig: Rig, sessions: tuple[HubFrame, PointTable, PointTable]
) -> None:
    hub, ref, meas = sessions
    res = flap_from_rig(hub, ref, meas)
    t = res.table
    assert len(t) == 18 * 17 and res.missing_reference == ()
    truth = true_flap(rig.radii_mm[t.marker_id - 1], t.azimuth_deg)
    err = t.flap_mm - truth
    rms = float(np.sqrt(np.mean(err**2)))
    assert rms < 0.55, f"flap RMS error {rms:.3f} mm"  # expected about 0.45 mm, see the module docstring
    # The reported standard errors explain the errors: z-scores with RMS near 1 (the
    # skipped-mean se is a little conservative at 10-20 revolutions).
    z = err / t.flap_se_mm
    assert 0.75 < float(np.sqrt(np.mean(z**2))) < 1.15
    assert t.flap_se_prop_mm is not None
    zp = err / t.flap_se_prop_mm
    assert 0.75 < float(np.sqrt(np.mean(zp**2))) < 1.15
    # r is the measured distance from the axis: within a few tenths of a mm of the layout
    # (the blade's cos(coning) shortens it by r (1 - cos 2.3 deg) = up to 1.6 mm).
    r_true = rig.radii_mm[t.marker_id - 1]
    assert np.all(np.abs(t.r_mm - r_true * np.cos(np.radians(0.0))) < 2.0)
    assert np.allclose(t.r_over_R, t.r_mm / 2100.0, rtol=0, atol=1e-15)
    assert np.all(t.n_used + t.n_rejected == 20)


def test_rows_are_the_spec_columns_then_the_uncertainty(
    sessions: tuple[HubFrame, PointTable, PointTable],
) -> None:
    hub, ref, meas = sessions
    t = flap_from_rig(hub, ref, meas).table
    rows = t.rows()
    assert all(tuple(r) == FLAP_CSV_COLUMNS for r in rows)
    assert tuple(c.name for c in t.columns()) == FLAP_CSV_COLUMNS
    # formats.md's nine, then the two added at the end (docs/formats.md).
    assert FLAP_CSV_COLUMNS == (
        "azimuth_index", "azimuth_deg", "marker_id", "r_mm", "r_over_R",
        "flap_mm", "flap_std_mm", "n_used", "n_rejected", "flap_u_mm", "flap_u95_mm",
    )  # fmt: skip
    # No calibration covariance: u is the scatter's with the reference's (flap_se_mm), and
    # U95 = t(dof) u, dof (Welch-Satterthwaite) between the smaller part's and the two's sum:
    # 20 revolutions measured and 10 of the reference, each less one and less its rejections.
    ref_used = {(int(a), int(m)): int(n) for a, m, n in zip(*_ref_counts(hub, ref), strict=True)}
    for r, full, se in zip(rows, t.full().rows(), t.flap_se_mm, strict=True):
        assert r["flap_u_mm"] == pytest.approx(se, rel=1e-12)
        nu_ref = ref_used[(r["azimuth_index"], r["marker_id"])] - 1
        assert min(r["n_used"] - 1, nu_ref) <= full["flap_dof"] <= r["n_used"] - 1 + nu_ref
        assert r["flap_u95_mm"] == pytest.approx(stats.t.ppf(0.975, full["flap_dof"]) * se, rel=1e-12)
        assert full["flap_dominant"] in ("scatter", "reference") and full["flap_u_calibration_mm"] is None
    keys = [(r["azimuth_index"], r["marker_id"]) for r in rows]
    assert keys == sorted(keys)
    assert rows[17 * 5]["azimuth_deg"] == 100.0  # azimuth index 5 at 5 * 20 deg
    back = FlapTable.from_rows(json.loads(json.dumps(rows, allow_nan=False)), tip_radius_mm=2100.0)
    assert np.array_equal(back.flap_mm, t.flap_mm) and np.array_equal(back.n_used, t.n_used)
    json.dumps(t.to_dict(), allow_nan=False)


def _ref_counts(hub: HubFrame, ref: PointTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = reference_heights(hub.points_to_hub(ref))
    return h.azimuth_index, h.marker_id, h.n_used


def test_one_revolution_has_an_unknown_uncertainty_never_zero(rig: Rig) -> None:
    # A row of one revolution (a frame missing at the others) has no scatter to go by.
    pts = PointTable([0, 1, 2, 0], [3, 3, 3, 4], [1, 1, 1, 1], [[600.0, 0, 1.0], [600.0, 0, 1.2],
                     [600.0, 0, 0.9], [600.0, 0, 2.0]])  # fmt: skip
    ref = reference_heights(pts)
    meas = PointTable([0, 1, 0], [3, 3, 4], [1, 1, 1], [[600.0, 0, 3.0], [600.0, 0, 3.4], [600.0, 0, 5.0]])
    t = compute_flap(meas, ref, tip_radius_mm=2100.0, azimuths_per_rev=18).table
    rows = {r["azimuth_index"]: r for r in t.rows()}
    assert rows[4]["n_used"] == 1 and rows[4]["flap_std_mm"] == 0.0
    assert rows[4]["flap_u_mm"] is None and rows[4]["flap_u95_mm"] is None  # empty cells: unknown
    assert rows[3]["flap_u_mm"] > 0.0 and rows[3]["flap_u95_mm"] > rows[3]["flap_u_mm"]
    full = {r["azimuth_index"]: r for r in t.full().rows()}
    assert full[4]["flap_dominant"] is None and full[4]["flap_dof"] is None


def test_azimuth_deg_follows_azimuth0(rig: Rig) -> None:
    pts = PointTable([0, 1], [3, 3], [1, 1], [[600.0, 0, 1.0], [600.0, 0, 3.0]])
    ref = reference_heights(pts.select(np.array([True, False])))
    t = compute_flap(pts, ref, tip_radius_mm=2100.0, azimuths_per_rev=18, azimuth0_deg=-15.0).table
    assert t.azimuth_deg.tolist() == [-15.0 + 3 * 20.0]
    assert t.flap_mm.tolist() == [1.0]  # samples 0 and 2 mm above a reference at 1 mm
    assert t.flap_std_mm[0] == pytest.approx(np.sqrt(2.0))


def test_gross_outliers_are_rejected_and_flagged(sessions: tuple[HubFrame, PointTable, PointTable]) -> None:
    hub, ref, meas = sessions
    xyz = meas.xyz_mm.copy()
    hit = np.flatnonzero((meas.azimuth_index == 4) & (meas.marker_id == 17))[:2]
    xyz[hit] += 40.0 * hub.axis_rig  # two frames 40 mm off along the axis
    clean = flap_from_rig(hub, ref, meas)
    dirty = flap_from_rig(hub, ref, meas.with_xyz(xyz, meas.cov_mm2))
    row = int(np.flatnonzero((dirty.table.azimuth_index == 4) & (dirty.table.marker_id == 17))[0])
    assert dirty.table.n_rejected[row] >= 2
    # Without the two outliers the row's mean is the clean one, within its own scatter.
    assert abs(dirty.table.flap_mm[row] - clean.table.flap_mm[row]) < 0.6
    s = dirty.samples
    flagged = (s.azimuth_index == 4) & (s.marker_id == 17) & ~s.used
    assert int(flagged.sum()) == int(dirty.table.n_rejected[row])
    assert np.all(s.flap_mm[flagged & (s.flap_mm > 80)] > 80)  # the 40 mm jumps are among them


def test_missing_reference_is_reported(sessions: tuple[HubFrame, PointTable, PointTable]) -> None:
    hub, ref, meas = sessions
    extra = PointTable([0], [0], [99], [[0.0, 0.0, 5000.0]], np.eye(3)[None])
    res = flap_from_rig(hub, ref, PointTable.concat([meas, extra]))
    assert res.missing_reference == ((0, 99),)
    assert 99 not in res.table.marker_id and 99 not in res.samples.marker_id
    with pytest.raises(FitError) as exc:
        flap_from_rig(hub, ref.select(ref.marker_id == 1), meas.select(meas.marker_id == 2))
    assert exc.value.reason == "no_reference"


def test_samples_carry_every_revolution(sessions: tuple[HubFrame, PointTable, PointTable]) -> None:
    hub, ref, meas = sessions
    res = flap_from_rig(hub, ref, meas)
    s = res.samples
    assert len(s) == len(meas)
    order = np.lexsort((s.marker_id, s.azimuth_index, s.revolution))
    assert np.array_equal(order, np.arange(len(s)))
    # The table's mean is the mean of the used samples.
    row = 40
    a, m = res.table.azimuth_index[row], res.table.marker_id[row]
    sel = (s.azimuth_index == a) & (s.marker_id == m) & s.used
    assert s.flap_mm[sel].mean() == pytest.approx(res.table.flap_mm[row], abs=1e-12)
