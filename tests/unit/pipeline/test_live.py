"""The live fit of one revolution (flapscope.pipeline.live) against the synthetic rig's truth.

The small preset's rig measured without rendering (flapscope.synth.measured): with exact
centroids the chain is exact, so each revolution's station flap must be that revolution's
true one (synth.rotor_truth ``expected`` of that revolution alone) within 0.02 mm (measured
0.003 mm: the mode fit's polynomial against the model's shape), and the revolution's cone and
tip-path-plane tilts the truth's within 0.001 deg. With 0.05 px of centroid noise the live
cones averaged over the revolutions are the session's (the ordinary fit over all of them)
within 0.01 deg: the same chain, linear to the mode fits' rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.pipeline import reference_result, session_result
from flapscope.pipeline.errors import ProcessingError
from flapscope.pipeline.live import LiveRevolution, live_revolution, parse_points
from flapscope.rotor.periodic import flap_harmonics
from flapscope.synth.measured import FrameSimulator, session_of
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.rotor_truth import RotorTruth
from flapscope.vision.measure import StereoRig

STATION_MM = 0.02
ANGLE_DEG = 0.001
MEAN_CONE_DEG = 0.01
REVS = 3


def _setup(sigma_px: float):  # type: ignore[no-untyped-def]
    rig = SyntheticRig.from_preset("small", seed=0)
    sim = FrameSimulator(rig)
    stereo = StereoRig.from_calibration(rig.calibration)
    rng = np.random.default_rng(0)
    state = rig.state("750rpm-col4-down")
    rf = sim.frames(rig.reference, 2, stereo=stereo, sigma_px=sigma_px, rng=rng)
    mf = sim.frames(state, REVS, stereo=stereo, sigma_px=sigma_px, rng=rng)
    ref = reference_result(rig.campaign, session_of(rig, rig.reference), rf, rig=stereo)
    return rig, stereo, state, ref, mf


def test_each_revolution_is_its_truth_with_exact_centroids() -> None:
    rig, stereo, state, ref, mf = _setup(0.0)
    n_az = rig.rotor.azimuths_per_rev
    x_s = rig.campaign.track_settings.station_r_over_R
    ref_frames = {(r, a) for r in range(2) for a in range(n_az)}
    for rev in range(REVS):
        live = live_revolution(rig.campaign, [f for f in mf if f.revolution == rev], ref, rig=stereo)
        assert LiveRevolution.from_dict(live.to_dict()) == live
        truth = RotorTruth(
            rig,
            {state.label: {(rev, a) for a in range(n_az)}, rig.reference.label: ref_frames},
            station_r_mm=x_s * rig.rotor.tip_radius_mm,
        )
        assert [a.azimuth_index for a in live.azimuths] == list(range(n_az))
        psi, beta = [], []
        for a in live.azimuths:
            want = truth.own(state, a.blade, a.azimuth_index).flap_expected_mm
            assert want is not None
            assert a.station_flap_mm == pytest.approx(want, abs=STATION_MM), (rev, a.azimuth_index)
            psi.append(a.psi_deg)
            beta.append(truth.beta_deg(want))
        fit = flap_harmonics(psi, beta, per_rev=n_az)
        c, s = fit.harmonic(1)
        assert live.cone_deg == pytest.approx(fit.offset, abs=ANGLE_DEG)
        assert live.tilt_1c_deg == pytest.approx(c, abs=ANGLE_DEG)
        assert live.tilt_1s_deg == pytest.approx(s, abs=ANGLE_DEG)
        assert live.tilt_deg == pytest.approx(np.hypot(c, s), abs=ANGLE_DEG)
        # The tip is further out than the station: a coning blade is higher there.
        assert all(a.tip_flap_mm > a.station_flap_mm for a in live.azimuths)


def test_the_live_cones_average_to_the_sessions_cone_with_noise() -> None:
    rig, stereo, state, ref, mf = _setup(0.05)
    cones = [
        live_revolution(rig.campaign, [f for f in mf if f.revolution == rev], ref, rig=stereo).cone_deg
        for rev in range(REVS)
    ]
    result = session_result(
        rig.campaign, session_of(rig, state), mf, ref, rig=stereo, n_boot=0, paper_fit=False
    )
    assert result.rotor is not None
    assert float(np.mean(cones)) == pytest.approx(result.rotor.tip_path_plane["cone_deg"], abs=MEAN_CONE_DEG)


def test_frames_of_several_revolutions_are_refused() -> None:
    rig, stereo, _state, ref, mf = _setup(0.0)
    with pytest.raises(ProcessingError, match="one revolution"):
        live_revolution(rig.campaign, mf, ref, rig=stereo)


def test_a_clients_points_are_checked_naming_the_field() -> None:
    _rig, _stereo, _state, _ref, mf = _setup(0.0)
    good = mf[0].to_dict()
    del good["revolution"], good["azimuth_index"]
    fp = parse_points(good, revolution=7, azimuth_index=3, where="frames[0]")
    assert (fp.revolution, fp.azimuth_index, fp.n_points) == (7, 3, mf[0].n_points)
    n = mf[0].n_points
    bad = [
        (
            {**good, "cov_mm2": good["cov_mm2"][:-1]},
            f"points.cov_mm2: has shape {n - 1} x 3 x 3, not {n} x 3 x 3",
        ),
        (
            {**good, "uv_left": [[float("nan"), 0.0]] * n},
            "points.uv_left: has a value that is not a finite number",
        ),
        ({k: v for k, v in good.items() if k != "sigma_px"}, "points: lacks 'sigma_px'"),
        ({**good, "xyz_rig_mm": "many"}, "points.xyz_rig_mm: must be a list"),
        ({**good, "rejected": {"small": -1}}, "points.rejected: must map a reason to a count"),
        ({**good, "group": [0] * (n + 1)}, f"points.group: must be {n} integer(s)"),
        ([], "points: must be an object"),
    ]
    for data, want in bad:
        with pytest.raises(ValueError, match=r"^frames\[0\]: ") as info:
            parse_points(data, revolution=0, azimuth_index=0, where="frames[0]")
        assert want in str(info.value), (want, str(info.value))
