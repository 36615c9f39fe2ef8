"""Section pitch and elastic twist from chordwise marker pairs, against exact truth.

The points come from support/torsion_blade.py: a flapped, lagged blade whose sections are
pitched by the command, a built-in twist and a known elastic twist (harmonics against azimuth
times the first torsion mode along the span). Without noise every figure must come back to
rounding (1e-9 deg, 1e-7 mm); with noise, within what the noise allows, and the U95 must hold
the truth about 95 % of the time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.torsion_blade import BladeState, E, M, R, layout, mode, points

from flapscope.formats.exports import csv_text
from flapscope.rotor.flap import compute_flap, reference_heights
from flapscope.rotor.torsion import section_samples
from flapscope.rotor.torsion_fits import coverage_factor
from flapscope.rotor.torsion_layout import torsion_stations
from flapscope.rotor.torsion_table import CommandedPitch, TorsionTable, torsion_table

RADII = (700.0, 1200.0, 1700.0, 2000.0)
COLLECTIVE, CYCLIC = 6.0, 1.5
BACKLASH = 0.1  # the blade's collective is the command's plus this (actuator backlash)


def builtin(r: np.ndarray) -> np.ndarray:
    """The blade's own twist, -8 deg from hinge to tip: in the reference and every state alike."""
    return np.asarray(-8.0 * (r - E) / (R - E))


def elastic(r: np.ndarray, psi_deg: float) -> np.ndarray:
    """Elastic twist (deg): a root offset (the backlash) plus the first mode times harmonics."""
    p = math.radians(psi_deg)
    tip = -0.4 + 0.25 * math.cos(p - math.radians(30.0)) + 0.06 * math.sin(2 * p) + 0.02 * math.cos(3 * p)
    return np.asarray(BACKLASH + tip * mode(r))


def measured_state(rev: int, az: int) -> BladeState:
    psi = az * 360.0 / M
    cmd = COLLECTIVE + CYCLIC * math.cos(math.radians(psi))
    coning = 0.05 + 0.01 * math.cos(math.radians(psi - 10.0))  # rad: a 3 deg cone, 1/rev
    return BladeState(coning, 2e-5, 0.4 + 0.05 * math.cos(math.radians(psi)),
                      lambda r: cmd + builtin(r) + elastic(r, psi))  # fmt: skip


def reference_state(rev: int, az: int) -> BladeState:
    return BladeState(0.001, 0.0, 0.0, builtin)


def sections(markers, state, *, revolutions=3, sign=1.0, noise=0.0, seed=0, drop=()):  # type: ignore[no-untyped-def]
    stations = torsion_stations(markers)
    pts = points(markers, state, revolutions=revolutions, sign=sign, noise_mm=noise, seed=seed, drop=drop)
    axis_ids = [m.id for m in markers if m.chord_mm == 0.0]
    rotation = "ccw" if sign > 0 else "cw"
    return pts, section_samples(pts, stations, rotation=rotation, hinge_offset_mm=E, axis_marker_ids=axis_ids)


def table(markers, *, sign=1.0, noise=0.0, revolutions=3, drop=(), seed=0) -> TorsionTable:  # type: ignore[no-untyped-def]
    _, meas = sections(markers, measured_state, revolutions=revolutions, sign=sign, noise=noise, seed=seed,
                       drop=drop)  # fmt: skip
    _, ref = sections(
        markers, reference_state, revolutions=revolutions, sign=sign, noise=noise, seed=seed + 1
    )
    return torsion_table(
        meas, ref, torsion_stations(markers), commanded=CommandedPitch(COLLECTIVE, CYCLIC),
        reference_commanded=CommandedPitch(0.0, 0.0), tip_radius_mm=R, hinge_offset_mm=E,
        azimuths_per_rev=M,
    )  # fmt: skip


def truth(t: TorsionTable) -> np.ndarray:
    d = t.rows_data
    radii = {st.station: st.radius_mm for st in t.stations}
    return np.array(
        [elastic(np.array([radii[int(s)]]), a * 360.0 / M)[0] for a, s in zip(d["azimuth_index"], d["station"], strict=True)]
    )  # fmt: skip


def test_layout_stations() -> None:
    markers = layout(RADII, axis_radii=(900.0, 1000.0))
    stations = torsion_stations(markers)
    assert [s.station for s in stations] == [1, 2, 3, 4]
    assert [(s.fore_id, s.aft_id, s.chord_span_mm) for s in stations][:2] == [(1, 2, 65.0), (3, 4, 65.0)]
    assert [s.radius_mm for s in stations] == list(RADII)
    # Nearby radii still make a station; a whole diameter apart (and one chord) do not.
    # The section measured is the aft marker's when the fore one is on the pitch axis, else a mix.
    assert torsion_stations(layout((700.0,), aft_dr=30.0))[0].radius_mm == 730.0
    assert torsion_stations(layout((700.0,), fore=30.0, aft=-30.0, aft_dr=30.0))[0].radius_mm == 715.0
    assert torsion_stations(layout((700.0,), aft_dr=50.0)) == ()
    assert torsion_stations(layout((700.0,), aft=0.0, aft_dr=90.0)) == ()


def test_twist_flap_and_offset_come_back_exactly() -> None:
    markers = layout(RADII, axis_radii=(900.0, 1000.0, 1450.0))
    t = table(markers)
    d = t.rows_data
    assert len(t) == len(RADII) * M
    np.testing.assert_allclose(d["twist_deg"], truth(t), atol=1e-9)
    # theta is the command, the built-in twist and the elastic twist; theta_ref the built-in.
    np.testing.assert_allclose(d["theta_deg"] - d["theta_ref_deg"], d["commanded_deg"] + truth(t), atol=1e-9)
    np.testing.assert_array_equal(d["n_used"], 3)
    np.testing.assert_allclose(d["chord_scale"], 1.0, atol=1e-12)
    # Flap of the pitch axis: z(r) - z_ref(r) at the station's pitch-axis point.
    for row in t.rows():
        psi = row["azimuth_deg"]
        st = measured_state(0, row["azimuth_index"])
        ref = reference_state(0, 0)
        s = t.station(row["station"]).radius_mm - E
        want = (st.a - ref.a) * s + st.b * s * s
        assert row["flap_axis_mm"] == pytest.approx(want, abs=1e-7), psi
        # Lag behind by zeta about the hinge: the section trails by (r - e) sin(zeta) ...
        assert row["inplane_mm"] == pytest.approx(-s * math.sin(math.radians(st.lag_deg)), abs=1e-7)
        assert row["twist_u95_deg"] == pytest.approx(0.0, abs=1e-9)
    # ... and the CSV has every column, read back from the JSON alike.
    again = TorsionTable.from_dict(t.to_dict())
    assert again.rows() == t.rows()
    assert csv_text(again) == csv_text(t)
    assert csv_text(t).splitlines()[0] == ",".join(c.name for c in TorsionTable.COLUMNS)


def test_the_flap_slope_is_removed() -> None:
    """On a blade coned 3 deg, atan2(dz, d_chord) reads the pitch short by the cosine of the slope."""
    markers = layout(RADII)
    pts, s = sections(markers, measured_state, revolutions=1)
    t = table(markers, revolutions=1)
    np.testing.assert_allclose(t.rows_data["twist_deg"], truth(t), atol=1e-9)
    # The naive angle of the inner pair (5 deg of pitch, 4.7 deg of slope) is 0.018 deg short.
    i = (pts.revolution == 0) & (pts.azimuth_index == 0)
    p = {int(m): x for m, x in zip(pts.marker_id[i], pts.xyz_mm[i], strict=True)}
    d = p[1] - p[2]
    motion = np.array([0.0, 1.0, 0.0])
    naive = math.degrees(math.atan2(d[2], d @ motion))
    exact = float(s.theta_deg[(s.revolution == 0) & (s.azimuth_index == 0) & (s.station == 1)][0])
    st = measured_state(0, 0)
    assert s.slope_deg[0] == pytest.approx(math.degrees(math.atan(st.a + 2 * st.b * 550.0)), abs=1e-3)
    assert exact - naive == pytest.approx(0.018, abs=0.001)
    assert exact == pytest.approx(COLLECTIVE + CYCLIC + builtin(np.array([700.0]))[0]
                                  + elastic(np.array([700.0]), 0.0)[0], abs=1e-9)  # fmt: skip


def test_clockwise_rotor_and_a_pair_at_nearby_radii() -> None:
    t = table(layout(RADII), sign=-1.0)
    np.testing.assert_allclose(t.rows_data["twist_deg"], truth(t), atol=1e-9)
    # The aft marker 20 mm further out: the span drops out of the pair through the slope, and
    # the twist is that of the aft marker's section (to the twist's curvature over 20 mm).
    near = layout(RADII, aft_dr=20.0, axis_radii=(900.0, 1000.0, 1450.0))
    tn = table(near)
    assert [s.radius_mm for s in tn.stations] == [r + 20.0 for r in RADII]
    assert np.max(np.abs(tn.rows_data["twist_deg"] - truth(tn))) < 0.001


def test_harmonics_commanded_pitch_and_the_first_mode() -> None:
    t = table(layout(RADII))
    for law in t.laws:
        assert law.fit is not None and law.failure is None
        r = t.station(law.station).radius_mm
        phi = mode(np.array([r]))[0]
        assert law.fit.offset_mm == pytest.approx(BACKLASH - 0.4 * phi, abs=1e-9)
        h1 = law.fit.harmonic(1)
        assert h1.amplitude_mm == pytest.approx(0.25 * phi, abs=1e-9)
        # 0.25 cos(psi - 30) = 0.25 sin(psi + 60)
        assert h1.phase_deg == pytest.approx(60.0, abs=1e-6)
        assert law.fit.harmonic(2).amplitude_mm == pytest.approx(0.06 * phi, abs=1e-9)
        assert law.fit.harmonic(3).amplitude_mm == pytest.approx(0.02 * phi, abs=1e-9)
        assert law.fit.harmonic(5).amplitude_mm == pytest.approx(0.0, abs=1e-9)
        # Measured pitch 1/rev = command (1.5 cos psi) + twist's.
        p1 = law.pitch_1rev()
        assert p1 is not None
        a = CYCLIC + 0.25 * phi * math.cos(math.radians(30.0))
        b = 0.25 * phi * math.sin(math.radians(30.0))
        assert p1["amplitude_deg"] == pytest.approx(math.hypot(a, b), abs=1e-9)
        assert law.to_dict()["commanded_1rev"]["amplitude_deg"] == CYCLIC
        assert law.to_dict()["commanded_1rev"]["phase_deg"] == 90.0
    for span in t.span:
        p = math.radians(span.azimuth_deg)
        tip = -0.4 + 0.25 * math.cos(p - math.radians(30.0)) + 0.06 * math.sin(2 * p) + 0.02 * math.cos(3 * p)
        assert span.failure is None and span.n_stations == 4 and span.dof == 2
        assert span.root_deg == pytest.approx(BACKLASH, abs=1e-9)
        assert span.tip_deg == pytest.approx(tip, abs=1e-9)
        assert span.rms_deg == pytest.approx(0.0, abs=1e-9)
    rows = t.rows()
    assert all(row["span_fit_deg"] == pytest.approx(row["twist_deg"], abs=1e-9) for row in rows)
    assert all(row["twist_law_deg"] == pytest.approx(row["twist_deg"], abs=1e-9) for row in rows)


def test_a_missing_partner_costs_its_pair_and_still_gives_flap() -> None:
    markers = layout(RADII)
    drop = [(1, 5, 4), (2, 5, 4)]  # the aft marker of station 2 at azimuth 5, revolutions 1 and 2
    t = table(markers, drop=drop)
    d = t.rows_data
    row = (d["azimuth_index"] == 5) & (d["station"] == 2)
    assert int(d["n_used"][row][0]) == 1
    assert t.single[2] == 2 and t.single[1] == 0
    np.testing.assert_allclose(d["twist_deg"], truth(t), atol=1e-9)
    # One revolution there: its U95 is unknown (empty in the CSV), not 0.
    assert math.isnan(float(d["twist_u95_deg"][row][0]))
    assert next(r for r in t.rows() if r["azimuth_index"] == 5 and r["station"] == 2)["twist_u95_deg"] is None
    # The fore marker (id 3) still has its flap in those frames.
    meas = points(markers, measured_state, revolutions=3, drop=drop)
    ref = points(markers, reference_state, revolutions=3)
    flap = compute_flap(meas, reference_heights(ref), tip_radius_mm=R, azimuths_per_rev=M)
    s = flap.samples
    here = (s.azimuth_index == 5) & (s.marker_id == 3)
    assert sorted(s.revolution[here].tolist()) == [0, 1, 2]
    assert int(((s.azimuth_index == 5) & (s.marker_id == 4)).sum()) == 1


def test_with_noise_the_twist_is_within_its_u95() -> None:
    """0.1 mm per axis on every point, 20 revolutions: per frame the pair's angle scatters by about
    sqrt(2) 0.1 / 65 rad (0.12 deg); the mean over 20, minus the reference's, by 0.04 deg."""
    markers = layout(RADII, axis_radii=(900.0, 1000.0, 1450.0))
    t = table(markers, noise=0.1, revolutions=20, seed=4)
    d = t.rows_data
    err = d["twist_deg"] - truth(t)
    sigma_frame = math.degrees(math.sqrt(2.0) * 0.1 / 65.0)
    assert np.median(d["twist_std_deg"]) == pytest.approx(sigma_frame, rel=0.15)
    assert float(np.sqrt(np.mean(err**2))) < 2.0 * sigma_frame * math.sqrt(2.0 / 20.0)
    inside = np.abs(err) <= d["twist_u95_deg"]
    assert 0.85 <= inside.mean() <= 1.0, inside.mean()
    assert coverage_factor(19.0) == pytest.approx(2.093, abs=1e-3)
    # The span fit sees the noise in its residual and its uncertainty.
    assert all(s.tip_se_deg is not None and 0.0 < s.tip_se_deg < 0.2 for s in t.span)


def _tilted(points, tilt_deg: float):  # type: ignore[no-untyped-def]
    """The same points in a hub frame tilted by ``tilt_deg`` about X (a shaft axis misfit)."""
    from flapscope.rotor.points import PointTable

    t = math.radians(tilt_deg)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(t), -math.sin(t)], [0.0, math.sin(t), math.cos(t)]])
    return PointTable(points.revolution, points.azimuth_index, points.marker_id, points.xyz_mm @ rot.T)


def test_a_tilted_hub_frame_cancels_against_the_reference() -> None:
    """A shaft axis fitted 0.2 deg off puts a 1/rev of 0.2 deg into every session's section pitch:
    the reference's law to 1/rev takes it out (its mean over azimuths alone would not)."""
    markers = layout(RADII, axis_radii=(900.0, 1000.0, 1450.0))
    stations = torsion_stations(markers)
    ids = [m.id for m in markers if m.chord_mm == 0.0]

    def sections(state):  # type: ignore[no-untyped-def]
        pts = _tilted(points(markers, state, revolutions=2), 0.2)
        return section_samples(pts, stations, rotation="ccw", hinge_offset_mm=E, axis_marker_ids=ids)

    meas, ref = sections(measured_state), sections(reference_state)
    assert np.ptp(ref.theta_deg[ref.station == 1]) > 0.35  # the reference sees the 1/rev too
    kw = {"commanded": CommandedPitch(COLLECTIVE, CYCLIC), "reference_commanded": CommandedPitch(0.0, 0.0),
          "tip_radius_mm": R, "hinge_offset_mm": E, "azimuths_per_rev": M}  # fmt: skip
    t = torsion_table(meas, ref, stations, **kw)  # type: ignore[arg-type]
    # Left: what the tilt does to a section pitched 6 to 8 deg more than the reference's (second order).
    assert np.max(np.abs(t.rows_data["twist_deg"] - truth(t))) < 0.002
    by_azimuth = torsion_table(meas, ref, stations, reference_model="azimuth", **kw)  # type: ignore[arg-type]
    assert np.max(np.abs(by_azimuth.rows_data["twist_deg"] - truth(t))) < 0.002
    assert by_azimuth.to_dict()["reference_model"] == "azimuth"
    with pytest.raises(ValueError, match="reference_model"):
        torsion_table(meas, ref, stations, reference_model="mean", **kw)  # type: ignore[arg-type]
