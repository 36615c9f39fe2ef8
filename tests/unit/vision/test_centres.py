"""Centre estimators against the synthetic rig's truth (paper preset, default noise).

Truth: the area centroid of each projected disk (``truth.centroid_*``), which is what every
estimator here measures before the perspective-bias correction (test_bias.py covers that).
Windows are cut around the rig's true centroids shifted by up to 2 px, as the candidate
pass leaves them.
"""

from __future__ import annotations

import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.vision.centres import METHODS, estimate_centres, extract_windows

FloatArray = np.ndarray


@pytest.fixture(scope="module")
def windows() -> tuple[np.ndarray, np.ndarray, FloatArray]:
    """Windows (M, 32, 32) of every visible marker in two paper-preset frames, origins, truth (M, 2)."""
    rig = SyntheticRig.from_preset("paper", seed=0)
    state = rig.states[1]
    rng = np.random.default_rng(5)
    wins, origins, truth = [], [], []
    for az in (0, 5):
        frame = rig.render_frame(state, 0, az)
        for side in ("left", "right"):
            t = getattr(frame.truth, f"centroid_{side}")[getattr(frame.truth, f"visible_{side}")]
            w, o, inside = extract_windows(getattr(frame, side), t + rng.uniform(-2.0, 2.0, t.shape), 32)
            wins.append(w[inside])
            origins.append(o[inside])
            truth.append(t[inside])
    return np.concatenate(wins), np.concatenate(origins), np.concatenate(truth)


def _rms(err: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def test_default_estimator_centre_rms_within_0_02_px_of_area_centroid(windows: tuple) -> None:
    win, org, truth = windows
    est = estimate_centres(win, org)
    assert est.ok.all(), f"{(~est.ok).sum()} of {len(est.ok)} markers refused"
    rms = _rms(est.centres - truth)
    worst = float(np.max(np.hypot(*(est.centres - truth).T)))
    # The bound is 0.05 px and its target 0.02 px; soft moments reach ~0.007 px.
    assert rms <= 0.02, f"soft-moment centre RMS {rms:.4f} px (max {worst:.4f}) over {len(truth)} markers"
    assert worst <= 0.05, f"worst centre error {worst:.4f} px"


@pytest.mark.parametrize("method", METHODS)
def test_every_estimator_within_0_05_px(windows: tuple, method: str) -> None:
    """The comparison of the module docstring, measured: each RMS is in the message."""
    win, org, truth = windows
    est = estimate_centres(win, org, method=method)  # type: ignore[arg-type]
    err = est.centres[est.ok] - truth[est.ok]
    rms = _rms(err)
    assert est.ok.mean() >= 0.95, f"{method}: {(~est.ok).sum()} refused"
    assert rms <= 0.05, f"{method}: centre RMS {rms:.4f} px over {est.ok.sum()} markers"


def test_default_beats_plain_moments(windows: tuple) -> None:
    """Soft thresholding removes the noise of interior and background pixels: a clear gain."""
    win, org, truth = windows
    soft = _rms(estimate_centres(win, org).centres - truth)
    plain = _rms(estimate_centres(win, org, method="moments").centres - truth)
    assert soft < 0.8 * plain, f"soft moments {soft:.4f} px against plain moments {plain:.4f} px"


def test_sigma_px_predicts_the_scatter(windows: tuple) -> None:
    """The propagated standard error matches the observed error to within a factor of 2."""
    win, org, truth = windows
    est = estimate_centres(win, org)
    observed = float(np.sqrt(np.mean((est.centres - truth) ** 2)))  # per coordinate
    predicted = float(np.sqrt(np.mean(est.sigma_px**2)))
    assert 0.5 <= observed / predicted <= 2.0, f"observed {observed:.4f} px, predicted {predicted:.4f} px"


def test_quality_fields(windows: tuple) -> None:
    """Axes ~ 20 px (44 mm at ~5 m, f ~ 2226 px), contrast ~ 190 DN, small edge residual."""
    win, org, _ = windows
    est = estimate_centres(win, org)
    assert np.all((est.axes[:, 0] > 17) & (est.axes[:, 0] < 23)), est.axes[:, 0]
    assert np.all(est.axes[:, 1] <= est.axes[:, 0])
    assert np.all(np.abs(est.contrast - 190.0) < 25.0), est.contrast
    assert np.all(est.residual < 0.1), est.residual.max()
    assert np.all((est.angle_deg >= 0) & (est.angle_deg < 180))


def test_dark_polarity_is_the_mirror_of_bright(windows: tuple) -> None:
    """A dark blob (255 - image) gives the same centre with ``dark=True``."""
    win, org, _ = windows
    bright = estimate_centres(win[:8], org[:8])
    dark = estimate_centres((255.0 - win[:8]).astype(np.float32), org[:8], dark=True)
    assert np.allclose(bright.centres, dark.centres, atol=1e-4)


def test_unknown_method_is_refused(windows: tuple) -> None:
    win, org, _ = windows
    with pytest.raises(ValueError, match="unknown centre method"):
        estimate_centres(win[:1], org[:1], method="magic")  # type: ignore[arg-type]
