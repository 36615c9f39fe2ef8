"""The per-frame function against the rig's truth: points, order, residuals, covariances, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.measure import (
    FrameError,
    FrameMeasurement,
    MeasureOptions,
    StereoRig,
    expected_marker_px,
    measure_pair,
    refine_many_with_bias,
    refine_with_bias,
)


@pytest.fixture(scope="module")
def setup():  # type: ignore[no-untyped-def]
    rig = SyntheticRig.from_preset("paper", seed=0)
    sr = StereoRig.from_calibration(rig.calibration)
    frames = [rig.render_frame(rig.states[1], 0, az) for az in (0, 9)]  # along and across the baseline
    return rig, sr, frames


def _errors(fm: FrameMeasurement, truth) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    d = np.linalg.norm(fm.xyz_rig_mm[:, None, :] - truth.centre_rig_mm[None], axis=2)
    j = d.argmin(axis=1)
    return fm.xyz_rig_mm - truth.centre_rig_mm[j], j


@pytest.mark.parametrize("method", ["points", "q"])
def test_points_against_truth(setup, method: str) -> None:  # type: ignore[no-untyped-def]
    """17 points, in order along the blade, 3D RMS <= 0.25 mm before and <= 0.12 mm after the
    bias correction (measured ~0.13 and ~0.06 mm: the bias is systematic and both views share
    it, so it mostly moves points in depth)."""
    _, sr, frames = setup
    for fr in frames:
        fm = measure_pair(fr.left, fr.right, sr, options=MeasureOptions(triangulation=method))  # type: ignore[arg-type]
        err, j = _errors(fm, fr.truth)
        assert len(fm) == 17
        assert np.all(np.diff(j) == 1) or np.all(np.diff(j) == -1), f"not in blade order: {j}"
        rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
        fixed = refine_with_bias(fm, fr.truth.normal_rig.mean(axis=0), 44.0, sr, method=method)  # type: ignore[arg-type]
        err_b, _ = _errors(fixed, fr.truth)
        rms_b = float(np.sqrt(np.mean(np.sum(err_b**2, axis=1))))
        msg = f"{method}: 3D RMS {rms:.3f} mm, {rms_b:.3f} mm after bias correction"
        assert rms <= 0.25 and rms_b <= 0.12 and rms_b < rms, msg
        assert fm.residual_px.max() < 0.05, fm.residual_px.max()
        # The propagated covariance explains the error to a factor of 3.
        pred = float(np.sqrt(np.mean(np.trace(fixed.cov_mm2, axis1=1, axis2=2))))
        assert 1 / 3 < rms_b / pred < 3, f"{msg}; predicted {pred:.3f} mm"


def test_frames_refined_together_are_each_as_refined_alone(setup) -> None:  # type: ignore[no-untyped-def]
    """The batch of a revolution's frames (labelling's) gives every frame what it gives alone:
    each point is corrected and triangulated on its own (to 1e-9 mm and px: the same sums in
    another order at most), an empty frame stays empty, and nothing of a frame is mixed up."""
    _, sr, frames = setup
    fms = [measure_pair(fr.left, fr.right, sr) for fr in frames]
    empty = FrameMeasurement(
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros((0, 3)),
        np.zeros(0),
        np.zeros((0, 3, 3)),
        np.zeros((0, 2)),
        {"left:small": 2},
    )
    normal = np.array([0.0, 0.0, 1.0])
    batch = refine_many_with_bias([fms[0], empty, fms[1]], normal, 44.0, sr)
    assert batch[1] is empty
    for alone, together in zip(
        (refine_with_bias(fm, normal, 44.0, sr) for fm in fms), (batch[0], batch[2]), strict=True
    ):
        for name in ("uv_left", "uv_right", "xyz_rig_mm", "residual_px", "cov_mm2", "sigma_px"):
            assert np.allclose(getattr(together, name), getattr(alone, name), rtol=0, atol=1e-9), name
        assert together.rejected == alone.rejected
    # And the correction did something: the centres moved by the bias (hundredths of a pixel).
    moved = np.abs(batch[0].uv_left - fms[0].uv_left).max()
    assert 1e-3 < moved < 0.2, moved


def test_methods_agree(setup) -> None:  # type: ignore[no-untyped-def]
    _, sr, frames = setup
    fr = frames[0]
    a = measure_pair(fr.left, fr.right, sr, options=MeasureOptions(triangulation="points"))
    b = measure_pair(fr.left, fr.right, sr, options=MeasureOptions(triangulation="q"))
    assert np.abs(a.xyz_rig_mm - b.xyz_rig_mm).max() < 0.05


def test_json_round_trip(setup) -> None:  # type: ignore[no-untyped-def]
    _, sr, frames = setup
    fm = measure_pair(frames[1].left, frames[1].right, sr)
    back = FrameMeasurement.from_dict(json.loads(json.dumps(fm.to_dict())))
    for name in ("uv_left", "uv_right", "xyz_rig_mm", "residual_px", "cov_mm2", "sigma_px"):
        assert np.array_equal(getattr(back, name), getattr(fm, name)), name
    assert back.rejected == fm.rejected


def test_a_frame_without_markers_raises_with_the_reason(setup) -> None:  # type: ignore[no-untyped-def]
    _, sr, frames = setup
    blank = np.full((2048, 2048), 28, dtype=np.uint8)
    with pytest.raises(FrameError, match="no marker found in the left image") as err:
        measure_pair(blank, frames[0].right, sr)
    assert err.value.reason == "no_markers"
    with pytest.raises(FrameError) as err:
        measure_pair(blank[:100], blank, sr)
    assert err.value.reason == "image_size"


def test_small_preset_with_options_for_its_marker_size() -> None:
    """The small preset renders 1024 px frames: 10 px markers need a finer candidate stride."""
    rig = SyntheticRig.from_preset("small", seed=0)
    sr = StereoRig.from_calibration(rig.calibration)
    fr = rig.render_frame(rig.states[1], 0, 3)
    size = expected_marker_px(rig.calibration, 44.0, 5000.0)
    assert 9.0 < size < 11.5, size
    fm = measure_pair(fr.left, fr.right, sr, options=MeasureOptions.for_marker_size(size))
    err = np.linalg.norm(fm.xyz_rig_mm[:, None, :] - fr.truth.centre_rig_mm[None], axis=2).min(axis=1)
    assert len(fm) == 17 and float(np.sqrt(np.mean(err**2))) < 0.5, (len(fm), err)
