"""The whole numerical chain on the synthetic rig, as the pipeline will call it: every result
JSON-safe with plain Python leaves, and the flap against truth end to end from rig-frame points."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from support.rotor_rig import make_rig, reference_shape

from flapscope.analysis import (
    amplitude_spectrum,
    cyclic_delta_at,
    fit_cyclic_sine,
    fit_free_sines,
    fit_marker_law,
    fit_modes,
    flap_rms_error,
    marker_series,
    moving_average_3,
    table3_report,
)
from flapscope.rotor import build_hub_frame, flap_from_rig, lead_lag


def _plain(x: Any) -> bool:
    """True when every leaf is a plain JSON type (numpy scalars are not)."""
    if isinstance(x, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in x.items())
    if isinstance(x, list):
        return all(_plain(v) for v in x)
    return x is None or type(x) in (bool, int, float, str)


def _flap(cyc: float):  # type: ignore[no-untyped-def]
    def f(r: np.ndarray, psi: np.ndarray, rev: int) -> np.ndarray:
        dr = r - 150.0
        p = np.radians(psi)
        beta = np.radians(2.0 + (0.3 + 0.4 * cyc) * np.sin(p - np.radians(60.0)) + 0.05 * np.cos(2 * p))
        return reference_shape(r, psi, rev) + dr * np.tan(beta) + 6.0 * (dr / 1950.0) ** 2

    return f


def _truth(rig: Any, cyc: float, marker_id: np.ndarray, psi: np.ndarray) -> np.ndarray:
    r = rig.radii_mm[marker_id - 1]
    return np.asarray(_flap(cyc)(r, psi, 0) - reference_shape(r, psi, 0))


def test_chain_from_rig_points_to_fits() -> None:
    rig = make_rig()
    ref, _ = rig.session(revolutions=5, seed=71)
    base_pts, _ = rig.session(revolutions=12, seed=72, flap=_flap(0.0))
    cyc_pts, _ = rig.session(revolutions=12, seed=73, flap=_flap(1.0))
    hub = build_hub_frame(ref, tip_radius_mm=2100.0, hinge_offset_mm=150.0, azimuths_per_rev=18)
    base = flap_from_rig(hub, ref, base_pts)
    cyc = flap_from_rig(hub, ref, cyc_pts)
    # End to end from noisy rig-frame points: the flap table against truth. Each row has
    # 12 revolutions against 5 of reference at ~1 mm along Z: about 0.6 mm expected.
    err = flap_rms_error(base.table.flap_mm, _truth(rig, 0.0, base.table.marker_id, base.table.azimuth_deg))
    assert err < 0.8, f"flap RMS error {err:.3f} mm"
    modes = fit_modes(base.table, hinge_offset_mm=150.0, samples=base.samples, n_boot=20)
    law = fit_marker_law(base.samples, 17, azimuths_per_rev=18)
    series = marker_series(base.samples, 17, azimuths_per_rev=18)
    spectrum = amplitude_spectrum(series.flap_mm, azimuths_per_rev=18)
    paper = fit_free_sines(moving_average_3(series.flap_mm), azimuths_per_rev=18, n_terms=2)
    delta = cyclic_delta_at(cyc.table, base.table, hinge_offset_mm=150.0)
    sine = fit_cyclic_sine(delta.azimuth_deg, delta.delta_mm)
    # 0.4 deg of 1/rev flap angle per cyclic degree at 0.7 R: (1470 - 150) tan(0.4 deg) = 9.2 mm.
    assert abs(sine.amplitude_mm - 1320.0 * np.tan(np.radians(0.4))) < 0.3
    assert abs(((sine.phase_deg + 60.0 + 180.0) % 360.0) - 180.0) < 2.0
    ll = lead_lag(hub.points_to_hub(base_pts), azimuths_per_rev=18)
    report = table3_report([0.0, 1.0], [10.0, 20.0], [10.5, 20.0], base_collective_deg=1.0)
    results = [hub, base, cyc, modes, law, series, spectrum, paper, delta, sine, ll, report, ref]
    for res in results:
        d = res.to_dict()
        assert _plain(d), type(res).__name__
        json.dumps(d, allow_nan=False)
