"""Marker detection on whole frames: found, refused, never mislocated.

"Mislocated" means a reported centre more than 0.1 px from the true area centroid of a
marker (the issue's bound); a marker that cannot be measured that well must be refused.
Synthetic-rig frames (paper preset) serve for the whole-frame cases; the disk renderer
of flapscope.vision.disks builds the touching and occluded cases, which the rig does not.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import pytest

from flapscope.synth import SyntheticRig
from flapscope.synth.raster import add_glint
from flapscope.vision.bias import projected_disk_centroids
from flapscope.vision.disks import Camera, finish, render_disks
from flapscope.vision.markers import Detections, DetectOptions, detect_markers

MISLOCATED_PX = 0.1


@lru_cache(maxsize=1)
def _rig() -> SyntheticRig:
    return SyntheticRig.from_preset("paper", seed=0)


@pytest.fixture(scope="module")
def frame():  # type: ignore[no-untyped-def]
    rig = _rig()
    return rig.render_frame(rig.states[2], 1, 3)


def _nearest(centres: np.ndarray, truth: np.ndarray) -> np.ndarray:
    if len(centres) == 0:
        return np.zeros(0)
    d = np.hypot(*(centres[:, None, :] - truth[None, :, :]).transpose(2, 0, 1))
    return np.asarray(d.min(axis=1))


def test_every_marker_found_once_and_nothing_else(frame) -> None:  # type: ignore[no-untyped-def]
    for side in ("left", "right"):
        det = detect_markers(getattr(frame, side))
        truth = getattr(frame.truth, f"centroid_{side}")[getattr(frame.truth, f"visible_{side}")]
        err = _nearest(det.centres, truth)
        assert len(det) == len(truth), (
            f"{side}: {len(det)} found, {len(truth)} visible; refused {det.rejected}"
        )
        assert err.max() < 0.05, f"{side}: worst centre error {err.max():.4f} px"
        assert isinstance(det, Detections)
        n = len(det)
        assert det.centres.shape == (n, 2) and det.axes.shape == (n, 2)
        for a in (det.angle_deg, det.contrast, det.residual, det.sigma_px):
            assert a.shape == (n,)


def test_under_exposed_markers_found_or_refused_never_mislocated() -> None:
    rig = _rig()
    dim = (3, 9, 15)
    fr = rig.render_frame(rig.states[2], 1, 3, underexposed=dim)
    for side in ("left", "right"):
        det = detect_markers(getattr(fr, side))
        truth = getattr(fr.truth, f"centroid_{side}")
        err = _nearest(det.centres, truth)
        assert np.all(err < MISLOCATED_PX), f"{side}: a centre {err.max():.3f} px off"
        dim_truth = truth[np.isin(fr.truth.marker_ids, dim)]
        found_dim = _nearest(dim_truth, det.centres) < MISLOCATED_PX
        # 30 % contrast (57 DN over the blade) is still 20 noise sigmas: all are found.
        assert found_dim.all(), f"{side}: under-exposed markers found {found_dim}"


def test_glints_rejected() -> None:
    rig = _rig()
    fr = rig.render_frame(rig.states[2], 1, 3, glints=8)
    for side in ("left", "right"):
        det = detect_markers(getattr(fr, side))
        truth = getattr(fr.truth, f"centroid_{side}")[getattr(fr.truth, f"visible_{side}")]
        glints = getattr(fr.truth, f"glints_{side}")
        err = _nearest(det.centres, truth)
        assert np.all(err < MISLOCATED_PX), f"{side}: detections off every marker by up to {err.max():.2f} px"
        assert len(det) <= len(truth), f"{side}: {len(det)} detections for {len(truth)} markers"
        away = _nearest(glints, truth) > 15.0  # glints that do not sit on a marker
        assert not np.any(_nearest(glints[away], det.centres) < 3.0), "a glint was reported as a marker"


# -- touching and occluded markers, rendered here ----------------------------------------------

K = np.array([[2226.0, 0.0, 1023.5], [0.0, 2226.0, 1023.5], [0.0, 0.0, 1.0]])
CAM = Camera(K, np.array([-0.05, 0.012, 0.0, 0.0, 0.0]), np.eye(3), np.zeros(3))
NORMAL = np.array([0.05, -0.1, -1.0]) / np.linalg.norm([0.05, -0.1, -1.0])


def _scene(
    centres: np.ndarray,
    seed: int,
    occluder: tuple[float, float, float] | None = None,
    occluder_rows: tuple[float, float] = (0.0, 2048.0),
    glint: tuple[float, float, float, float] | None = None,
) -> np.ndarray:
    """A 2048 x 2048 frame: 44 mm disks at ``centres`` (mm) on a 28 DN ground, blur 0.6 px, noise 2 DN.

    ``occluder`` (a, b, c): the half-plane a x + b y > c (pixels), within ``occluder_rows``, is
    painted over in ground grey before the blur, as an edge in front of the marker would hide it.
    ``glint`` (x, y, sigma_px, peak_dn): a Gaussian speck added after that, as the synthetic
    rig adds its glints (:func:`flapscope.synth.raster.add_glint`).
    """
    img = np.full((2048, 2048), 28.0)
    render_disks(
        img, CAM, centres, np.tile(NORMAL, (len(centres), 1)), 44.0, 218.0, blur_sigma_px=0.0, supersample=8
    )
    if occluder is not None:
        a, b, c = occluder
        yy, xx = np.mgrid[0:2048, 0:2048]
        cover = np.clip(a * xx + b * yy - c + 0.5, 0.0, 1.0) * (
            (yy >= occluder_rows[0]) & (yy < occluder_rows[1])
        )
        img = img * (1 - cover) + 28.0 * cover
    if glint is not None:
        add_glint(img, *glint)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    return finish(img, noise_dn=2.0, rng=np.random.default_rng(seed))


@pytest.mark.parametrize("gap_px", [-2.0, -1.0, 0.0, 0.5, 1.0, 2.5])
def test_touching_markers_found_or_refused_never_mislocated(gap_px: float) -> None:
    """Two disks whose images are ``gap_px`` apart (negative: overlapping)."""
    z = 5000.0
    dia_px = 44.0 * K[0, 0] / z
    sep_mm = (dia_px + gap_px) * z / K[0, 0]
    centres = np.array([[300.0, 200.0, z], [300.0 + sep_mm, 200.0, z]])
    truth = projected_disk_centroids(CAM, centres, NORMAL, 44.0)
    det = detect_markers(_scene(centres, seed=int(10 * gap_px) + 50))
    err = _nearest(det.centres, truth)
    assert len(det) <= 2
    assert np.all(err < MISLOCATED_PX), f"gap {gap_px} px: centres off by {err} px (refused {det.rejected})"
    # Measured: all found, split by the watershed when they touch (errors <= 0.02 px).
    assert len(det) == 2, f"gap {gap_px} px: {len(det)} found, refused {det.rejected}"


@pytest.mark.parametrize("depth_px", [0.3, 0.7, 1.5, 3.0, 6.0])
def test_partly_occluded_marker_found_or_refused_never_mislocated(depth_px: float) -> None:
    """A straight edge cuts ``depth_px`` into one disk's image (sagitta of the hidden cap); two
    whole disks elsewhere in the frame give the marker size that the remaining arc must match."""
    centres = np.array([[-400.0, 300.0, 5000.0], [600.0, -500.0, 5000.0], [900.0, 700.0, 5000.0]])
    truth = projected_disk_centroids(CAM, centres, NORMAL, 44.0)
    r_px = 44.0 * K[0, 0] / 5000.0 / 2.0
    x_cut = truth[0, 0] + r_px - depth_px  # hide x > x_cut, near the first disk only
    a, c = 1.0, x_cut
    det = detect_markers(
        _scene(centres, seed=7, occluder=(a, 0.0, c), occluder_rows=(truth[0, 1] - 30, truth[0, 1] + 30))
    )
    err = _nearest(det.centres, truth)
    assert np.all(err < MISLOCATED_PX), f"cut {depth_px} px: centres off by {err} px (refused {det.rejected})"
    assert len(det) >= 2, f"cut {depth_px} px: the whole disks were lost ({det.rejected})"
    if depth_px <= 3.0:  # measured from the arc that remains (>= 70 % of its rays): found
        assert len(det) == 3, f"cut {depth_px} px: refused {det.rejected}"


@pytest.mark.parametrize(
    "glint",
    [
        (1.0, 4.0, 1.5, 30.0),
        (1.05, 4.0, 1.5, 30.0),
        (1.0, 2.0, 1.5, 20.0),
        (1.1, 2.0, 1.0, 30.0),
        (0.9, 2.0, 1.0, 30.0),
    ],
)
def test_partly_occluded_marker_with_a_glint_on_its_arc_refused(
    glint: tuple[float, float, float, float],
) -> None:
    """The 3 px cut of the test above, which is measured from its arc, with a faint glint on
    what remains of the rim: ``glint`` (distance from the centre in radii, direction rad,
    sigma px, peak DN). At 20-30 DN the glint is under the hot-spot test, and it bends the
    edge outwards over a few rays by less than RANSAC's band, so the arc fit took it in:
    measured so, the centre was 0.11-0.13 px off (more than MISLOCATED_PX). A dark cover
    only moves edge points inwards, so an edge point outside the fitted ellipse by more than
    the single-disk shape check allows (0.15 px here) refuses the marker; the two whole disks
    are still found, within 0.05 px (measured: 0.008 px)."""
    centres = np.array([[-400.0, 300.0, 5000.0], [600.0, -500.0, 5000.0], [900.0, 700.0, 5000.0]])
    truth = projected_disk_centroids(CAM, centres, NORMAL, 44.0)
    r_px = 44.0 * K[0, 0] / 5000.0 / 2.0
    dist, direction, sigma, peak = glint
    spot = (truth[0, 0] + dist * r_px * np.cos(direction), truth[0, 1] + dist * r_px * np.sin(direction))
    img = _scene(
        centres,
        seed=7,
        occluder=(1.0, 0.0, truth[0, 0] + r_px - 3.0),
        occluder_rows=(truth[0, 1] - 30, truth[0, 1] + 30),
        glint=(*spot, sigma, peak),
    )
    det = detect_markers(img)
    err = _nearest(det.centres, truth)
    assert np.all(err < MISLOCATED_PX), f"glint {glint}: centres off by {err} px (refused {det.rejected})"
    assert _nearest(truth[:1], det.centres)[0] > 5.0, f"glint {glint}: the glinted arc was measured, {err} px"
    assert len(det) == 2 and np.all(err < 0.05), (
        f"glint {glint}: whole disks {err} px (refused {det.rejected})"
    )
    assert dict(det.rejected) == {"not_elliptical": 1}


def _ellipse(
    img: np.ndarray, x: float, y: float, axes: tuple[float, float], angle_deg: float, dn: float
) -> None:
    """Paint a uniform ellipse of full ``axes`` (px) centred at (x, y) px onto ``img`` (pixel k
    covers k - 0.5 to k + 0.5), at ``dn`` over the ground, by 8 x 8 supersampling."""
    r = int(np.ceil(max(axes) / 2 + 2))
    x0, y0 = int(np.floor(x)) - r, int(np.floor(y)) - r
    n, ss = 2 * r + 1, 8
    g = (np.arange(n * ss) + 0.5) / ss - 0.5
    gx, gy = np.meshgrid(x0 + g, y0 + g)
    t = np.radians(angle_deg)
    u = (gx - x) * np.cos(t) + (gy - y) * np.sin(t)
    v = (gy - y) * np.cos(t) - (gx - x) * np.sin(t)
    cover = ((2 * u / axes[0]) ** 2 + (2 * v / axes[1]) ** 2 <= 1.0).reshape(n, ss, n, ss).mean(axis=(1, 3))
    ys, xs = max(y0, 0), max(x0, 0)  # clipped to the image (a blob cut by its edge)
    img[ys : y0 + n, xs : x0 + n] += (
        dn * cover[ys - y0 :, xs - x0 :][: img.shape[0] - ys, : img.shape[1] - xs]
    )


def test_refusals_are_counted_by_reason() -> None:
    """A frame built with three markers (20 px, 13 px near the size floor, a dim 32 DN one) and
    one blob for each of four refusals: exactly the markers found, each refusal counted once.
    A frame of noise only has no candidate at all (the top-hat threshold is 12 noise sigmas)."""
    img = np.full((2048, 2048), 28.0)
    markers = np.array([[500.3, 500.6], [1000.5, 1500.5], [1300.5, 1500.5]])
    for (x, y), d, dn in zip(markers, (20.0, 13.0, 20.0), (190.0, 190.0, 32.0), strict=True):
        _ellipse(img, x, y, (d, d), 0.0, dn)
    _ellipse(img, 1100.5, 500.5, (46.0, 46.0), 0.0, 190.0)  # too_large: beyond max_diameter_px 32
    _ellipse(img, 1400.4, 500.2, (26.0, 10.0), 30.0, 190.0)  # elongated: axis ratio 0.38 < 0.55
    _ellipse(img, 3.0, 1000.3, (20.0, 20.0), 0.0, 190.0)  # image_edge: cut by the frame's edge
    img[1691:1709, 691:709] += 190.0  # not_elliptical: an 18 px square
    det = detect_markers(
        finish(cv2.GaussianBlur(img, (0, 0), 0.6), noise_dn=2.0, rng=np.random.default_rng(1))
    )
    assert len(det) == len(markers), f"{len(det)} found: {det.centres} (refused {det.rejected})"
    err = _nearest(markers, det.centres)
    assert np.all(err < MISLOCATED_PX), f"centres off by {err} px"
    assert dict(det.rejected) == {"too_large": 1, "elongated": 1, "image_edge": 1, "not_elliptical": 1}

    noise = detect_markers(finish(np.full((2048, 2048), 28.0), noise_dn=2.0, rng=np.random.default_rng(1)))
    assert len(noise) == 0 and dict(noise.rejected) == {}


def test_options_for_small_markers() -> None:
    """``for_marker_size`` picks a finer stride and size bounds for 10 px markers (small preset)."""
    o = DetectOptions.for_marker_size(10.0)
    assert (
        o.stride == 2 and o.min_diameter_px == pytest.approx(6.0) and o.max_diameter_px == pytest.approx(20.0)
    )


def test_colour_images_are_refused() -> None:
    with pytest.raises(ValueError, match="grayscale"):
        detect_markers(np.zeros((8, 8, 3), dtype=np.uint8))


@pytest.mark.parametrize("preset", ["paper", "small"])
def test_stress_frames_never_mislocated(preset: str) -> None:
    """Three pairs with 8 glints an image and three under-exposed markers each, at azimuths
    where the blade lies across, along and diagonal to the baseline. The small preset's
    markers (10 px) sit 2.3 px from the blade's edge, with the sky past it: some are refused
    there, none may be off. Measured: worst 0.06 px on both presets."""
    from flapscope.vision.markers import detect_markers_many
    from flapscope.vision.measure import expected_marker_px

    rig = SyntheticRig.from_preset(preset, seed=3)
    opts = DetectOptions.for_marker_size(expected_marker_px(rig.calibration, 44.0, 5000.0))
    found = total = 0
    for k, az in enumerate((0, 5, 13)):
        fr = rig.render_frame(rig.states[k + 1], k, az, glints=8, underexposed=(2 + k, 9, 16 - k))
        for side, det in zip(("left", "right"), detect_markers_many([fr.left, fr.right], opts), strict=True):
            truth = getattr(fr.truth, f"centroid_{side}")
            err = _nearest(det.centres, truth)
            assert np.all(err < MISLOCATED_PX), (
                f"{preset} az {az} {side}: {err.max():.3f} px off ({det.rejected})"
            )
            found += len(det)
            total += int(getattr(fr.truth, f"visible_{side}").sum())
    assert found >= 0.9 * total, f"{preset}: {found} of {total} markers found"
