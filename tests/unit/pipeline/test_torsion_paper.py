"""Twist on the paper preset: the paper's rig (2048 x 2048, 5 m, 44 mm markers) with an aft partner
for every third marker (flapscope.synth.torsion), against the truth of the frames rendered.

The reference and the 4 deg (down), 1.5 deg cyclic state, 12 revolutions each at every other
azimuth (9 of 18), rendered and measured in memory by two processes; then the pipeline's stage 2
as `flapscope process` runs it (hub frame, ids by the layout's 2D pattern, twist against the
reference at each station and azimuth). Tolerances:

- twist: RMS over the azimuths <= 0.05 deg at every station (the issue's bound). One frame's
  section pitch scatters by about 0.07 deg on this rig (the pair's depth difference over 62 mm,
  from 0.02 px centres): a mean over 12 revolutions is good to 0.02 deg, the reference's law to
  1/rev (fitted to all its 108 samples of the station) to 0.01 deg; what stays is the centres'
  sub-pixel error of a few thousandths of a pixel that comes back at one place on the disk
  revolution after revolution, about 0.02 deg per station and azimuth: 0.023 to 0.038 deg
  measured here (seed 0), and the U95 holds the truth at about 95 % of them (85 % asked, of
  54). 100 revolutions (the preset's): `python -m bench torsion` prints the figures.
- flap: the markers that also serve torsion have the same flap accuracy as in the one-line
  rig (the same frames without the aft markers and the twist, 3 revolutions): within 10 % and
  2 um of it.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from flapscope.formats import Session
from flapscope.pipeline import FramePoints, Measurer, measure_scene, reference_result, session_result
from flapscope.synth.campaign import plan_session
from flapscope.synth.config import preset
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.torsion import torsion_rig, torsion_truth
from flapscope.synth.truth import FrameTruth
from flapscope.vision.measure import StereoRig

pytestmark = pytest.mark.slow

STATES = ("50rpm-col0", "750rpm-col4-down-cyc1.5")
REVOLUTIONS = 12
FLAP_REVOLUTIONS = 3
AZIMUTHS = tuple(range(0, 18, 2))
TWIST_RMS_BOUND_DEG = 0.05

_WORKER: dict[str, Any] = {}


def paper_rig(torsion: bool) -> SyntheticRig:
    p = preset("paper")
    states = tuple(s for s in p.states if s.label in STATES)
    rig = SyntheticRig(replace(p.rig, calibration_pairs=4), p.rotor, p.flap, states, seed=0, name="synth-paper",
                       options=replace(p.options, revolutions=REVOLUTIONS))  # fmt: skip
    return torsion_rig(rig) if torsion else rig


def _init(torsion: bool, scene: dict[str, Any]) -> None:
    import cv2

    from flapscope.pipeline import ScenePrior

    cv2.setNumThreads(1)
    rig = paper_rig(torsion)
    _WORKER["rig"] = rig
    _WORKER["measurer"] = Measurer(rig.campaign, rig.calibration, ScenePrior.from_dict(scene))


def _frame(job: tuple[int, int, int, tuple[int, int], tuple[int, ...]]) -> tuple[FramePoints, FrameTruth]:
    i, rev, az, glints, under = job
    rig: SyntheticRig = _WORKER["rig"]
    f = rig.render_frame(rig.states[i], rev, az, glints=glints, underexposed=under)
    return _WORKER["measurer"].measure(f.left, f.right, revolution=rev, azimuth_index=az), f.truth


def measured(
    torsion: bool, revolutions: int
) -> tuple[SyntheticRig, dict[str, list[FramePoints]], list[FrameTruth]]:
    """Every frame of both states, measured (by state label), and their truth."""
    rig = paper_rig(torsion)
    probe = [rig.render_frame(rig.states[0], 0, az) for az in range(0, 18, 3)]
    scene = measure_scene(rig.campaign, rig.calibration, [(f.left, f.right) for f in probe], where="probe")
    jobs = []
    for i in range(len(rig.states)):
        frames, _ = plan_session(rig, i, revolutions, azimuths=AZIMUTHS)
        jobs += [(i, f.revolution, f.azimuth_index, f.glints, f.underexposed) for f in frames]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        2, mp_context=ctx, initializer=_init, initargs=(torsion, scene.to_dict())
    ) as pool:
        done = list(pool.map(_frame, jobs, chunksize=4))
    by_label: dict[str, list[FramePoints]] = {s.label: [] for s in rig.states}
    for (i, *_), (fp, _) in zip(jobs, done, strict=True):
        by_label[rig.states[i].label].append(fp)
    return rig, by_label, [t for _, t in done]


def session_of(rig: SyntheticRig, label: str) -> Session:
    s = rig.state(label)
    return Session(rig.name, s.label, s.role, s.rotor_speed_rpm, s.collective_deg, s.cyclic_deg,
                   rig.rotor.azimuths_per_rev, collective_approach=s.collective_approach)  # fmt: skip


def results(rig: SyntheticRig, frames: dict[str, list[FramePoints]], revolutions: int) -> Any:
    keep = {k: [f for f in v if f.revolution < revolutions] for k, v in frames.items()}
    stereo = StereoRig.from_calibration(rig.calibration)
    ref = reference_result(rig.campaign, session_of(rig, STATES[0]), keep[STATES[0]], rig=stereo)
    return session_result(
        rig.campaign, session_of(rig, STATES[1]), keep[STATES[1]], ref, rig=stereo, n_boot=0
    )


def flap_rms(
    rig: SyntheticRig, result: Any, truths: list[FrameTruth], ids: list[int], revolutions: int
) -> float:
    """RMS (mm) of the session's flap of ``ids`` against the mean true flap of the same frames."""
    frames = [t for t in truths if t.revolution < revolutions]
    want: dict[tuple[str, int, int], list[float]] = {}
    for t in frames:
        for mid, h in zip(t.marker_ids, t.flap_mm, strict=True):
            want.setdefault((t.label, t.azimuth_index, int(mid)), []).append(float(h))
    table = result.flap_table
    err = []
    for az, mid, h in zip(table.azimuth_index, table.marker_id, table.flap_mm, strict=True):
        if int(mid) in ids:
            truth = np.mean(want[(STATES[1], int(az), int(mid))]) - np.mean(
                want[(STATES[0], int(az), int(mid))]
            )
            err.append(float(h) - truth)
    return float(np.sqrt(np.mean(np.square(err))))


@pytest.fixture(scope="module")
def twisting() -> tuple[SyntheticRig, dict[str, list[FramePoints]], list[FrameTruth]]:
    return measured(True, REVOLUTIONS)


def test_twist_on_the_paper_preset_is_within_five_hundredths_of_a_degree(twisting) -> None:  # type: ignore[no-untyped-def]
    rig, frames, truths = twisting
    result = results(rig, frames, REVOLUTIONS)
    table = result.torsion
    assert table is not None
    want = {
        (r["azimuth_index"], r["station"]): r for r in torsion_truth(rig, truths) if r["session"] == STATES[1]
    }
    err: dict[int, list[float]] = {}
    inside = []
    for row in table.rows():
        truth = want[(row["azimuth_index"], row["station"])]
        # Every revolution's frame (a frame may lose a marker to a glint: that station is not in it).
        assert truth["n_frames"] - 1 <= row["n_used"] + row["n_rejected"] <= truth["n_frames"]
        e = row["twist_deg"] - float(truth["twist_expected_deg"])
        err.setdefault(row["station"], []).append(e)
        inside.append(abs(e) <= row["twist_u95_deg"])
    rms = {s: float(np.sqrt(np.mean(np.square(e)))) for s, e in sorted(err.items())}
    print("twist RMS against truth per station (deg):", {s: round(v, 4) for s, v in rms.items()})
    assert sorted(rms) == [1, 2, 3, 4, 5, 6] and all(len(e) == len(AZIMUTHS) for e in err.values())
    assert max(rms.values()) <= TWIST_RMS_BOUND_DEG, rms
    assert np.mean(inside) >= 0.85, np.mean(inside)
    # Markers labelled in (nearly) every frame: two lines, one id each.
    assert result.counts["points"] >= len(frames[STATES[1]]) * 23 - 3
    assert sum(table.single.values()) <= 2


def test_flap_of_the_markers_that_serve_torsion_is_as_accurate_as_on_one_line(twisting) -> None:  # type: ignore[no-untyped-def]
    rig, frames, truths = twisting
    plain_rig, plain_frames, plain_truths = measured(False, FLAP_REVOLUTIONS)
    ids = [st.fore_id for st in result_stations(rig)]
    torsion = flap_rms(rig, results(rig, frames, FLAP_REVOLUTIONS), truths, ids, FLAP_REVOLUTIONS)
    plain = flap_rms(
        plain_rig, results(plain_rig, plain_frames, FLAP_REVOLUTIONS), plain_truths, ids, FLAP_REVOLUTIONS
    )
    print(
        f"flap RMS of the stations' pitch-axis markers: {torsion:.4f} mm with the aft line, {plain:.4f} mm without"
    )
    assert ids == [2, 5, 8, 11, 14, 17]
    assert abs(torsion - plain) <= 0.1 * plain + 0.002


def result_stations(rig: SyntheticRig) -> Any:
    from flapscope.rotor.torsion_layout import torsion_stations

    return torsion_stations(rig.campaign.markers)
