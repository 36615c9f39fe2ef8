"""The zoo of rigs (flapscope.synth.zoo) at small size: each is what its name says, its
truth is consistent with its images, and its markers and targets are in view of both cameras.

Most checks use the truth functions (no images); each rig renders two frames (the
reference and 8 deg collective), as small as the rig's small preset.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from flapscope.cli import main
from flapscope.formats.images import decode_image
from flapscope.synth import FrameTruth, SyntheticRig
from flapscope.synth.campaign import encode_png, write_campaign
from flapscope.synth.geometry import distort_normalized, pixel_rays, project_points
from flapscope.synth.raster import polygon_centroid
from flapscope.synth.targets import WHITE_DN
from flapscope.synth.zoo import RIGS, fitted_field, rig_names, zoo_rig

# What each rig is said to be (docs/synth-truth.md): full size, small size, bit depth and
# white level, rotation, azimuths, blades, markers, distortion ("mild": |k1| 0.05,
# "strong": |k1| 0.25), baseline mm, distance mm.
SPEC: dict[str, tuple[tuple[int, int], tuple[int, int], int, int, str, int, int, int, str, float, float]] = {
    "paper": ((2048, 2048), (1024, 1024), 8, 255, "ccw", 18, 4, 17, "mild", 1400.0, 5000.0),
    "far-cross": ((1600, 1400), (1600, 1400), 8, 255, "cw", 24, 4, 12, "strong", 950.0, 4500.0),
    "parallel": ((1920, 1080), (1440, 810), 16, 4095, "ccw", 20, 3, 8, "mild", 1000.0, 5000.0),
    "vertical": ((2448, 2048), (1224, 1024), 8, 255, "cw", 36, 5, 20, "mild", 1400.0, 5000.0),
    "above": ((2048, 1536), (1280, 960), 16, 65535, "ccw", 24, 3, 14, "strong", 1200.0, 4500.0),
    "oblique": ((2560, 1920), (1920, 1440), 8, 255, "cw", 18, 4, 16, "mild", 1600.0, 6000.0),
    "swapped": ((2048, 1536), (1280, 960), 8, 255, "ccw", 20, 5, 10, "strong", 1400.0, 5000.0),
    "near-cross": ((2448, 2048), (1530, 1280), 16, 4095, "ccw", 18, 4, 17, "mild", 1800.0, 5000.0),
    "above-oblique": ((2560, 1920), (1920, 1440), 8, 255, "cw", 36, 3, 12, "strong", 1400.0, 5500.0),
}
NAMES = list(SPEC)
MEASUREMENT = "750rpm-col8"  # the largest flap of the small preset's states
MIN_MARKER_PX = 9.0
# The paper rig's small size is today's small preset (fixed by the tests that use it): its
# markers are 9.8 px at the hub's distance, 7.9 px (equal-area diameter) at worst over every
# azimuth, where the disk's far side is 5.6 m from a camera toed in 11 deg.
PAPER_SMALL_MIN_MARKER_PX = 7.5


@pytest.fixture(scope="module", params=NAMES)
def rig(request: pytest.FixtureRequest) -> SyntheticRig:
    return zoo_rig(str(request.param), "small", seed=0)


def name_of(rig: SyntheticRig) -> str:
    return rig.name.removeprefix("synth-").removesuffix("-small") if rig.name != "synth-small" else "paper"


def sample_frames(rig: SyntheticRig) -> Iterator[tuple[str, int]]:
    """(state label, azimuth index): the reference at 4 azimuths 90 deg apart, the 8 deg
    state at 4 others between them: 8 directions round the disk."""
    n = rig.rotor.azimuths_per_rev
    for k in range(4):
        yield rig.reference.label, k * n // 4
        yield MEASUREMENT, (k * n // 4 + n // 8) % n


def camera_centres(rig: SyntheticRig) -> tuple[np.ndarray, np.ndarray]:
    """Left and right camera centres (3,) mm, rig frame."""
    cal = rig.calibration
    return np.zeros(3), -cal.R_array.T @ cal.T_array


def optical_axes_closest(rig: SyntheticRig) -> tuple[float, float]:
    """Where the two optical axes come closest: the base-frame depth (mm, along the
    cameras' common viewing direction, as ``distance_mm``) of the midpoint between their
    closest points, and the gap (mm) between the axes there."""
    c_l, c_r = camera_centres(rig)
    d_l = np.array([0.0, 0.0, 1.0])
    d_r = rig.calibration.R_array.T @ d_l
    w = c_l - c_r
    b = float(d_l @ d_r)
    denom = 1.0 - b * b
    s = (b * float(d_r @ w) - float(d_l @ w)) / denom
    t = (float(d_r @ w) - b * float(d_l @ w)) / denom
    p_l, p_r = c_l + s * d_l, c_r + t * d_r
    rl, cl = rig.geometry.base_to_left
    mid_base = rl.T @ ((p_l + p_r) / 2) + cl
    return float(mid_base[2]), float(np.linalg.norm(p_l - p_r))


# -- each rig is what it is named --------------------------------------------------------------


def test_the_registry_names_every_rig_once() -> None:
    assert rig_names() == tuple(NAMES)
    assert all(RIGS[n].description and RIGS[n].summary for n in NAMES)
    with pytest.raises(ValueError, match="unknown rig 'nope'"):
        zoo_rig("nope")
    with pytest.raises(ValueError, match="unknown preset"):
        zoo_rig("above", "medium")


def test_the_zoo_covers_every_value_asked_for() -> None:
    rigs = [zoo_rig(n, "paper") for n in NAMES]
    sizes = {r.rig.image_size for r in rigs}
    assert {(1600, 1400), (1920, 1080), (2048, 1536), (2448, 2048), (2560, 1920)} <= sizes
    assert all(2.0e6 <= w * h <= 5.1e6 for w, h in sizes)
    assert {(r.rig.bit_depth, r.rig.white_level) for r in rigs} == {(8, 255), (16, 4095), (16, 65535)}
    assert {r.rotor.rotation for r in rigs} == {"cw", "ccw"}
    assert {18, 20, 24, 36} <= {r.rotor.azimuths_per_rev for r in rigs}
    assert {r.rotor.blade_count for r in rigs} == {3, 4, 5}
    counts = {r.rotor.marker_count for r in rigs}
    assert min(counts) == 8 and max(counts) == 20
    assert {r.rig.viewpoint for r in rigs} == {"below", "above"}
    assert {r.rig.toed_in for r in rigs} == {"both", "right"}


@pytest.mark.parametrize("name", NAMES)
def test_each_rig_is_as_documented(name: str) -> None:
    full_size, small_size, bits, white, rotation, n_az, blades, markers, dist, baseline, distance = SPEC[name]
    full, small = zoo_rig(name, "paper"), zoo_rig(name, "small")
    assert full.rig.image_size == full_size and small.rig.image_size == small_size
    for r in (full, small):
        assert (r.rig.bit_depth, r.rig.white_level) == (bits, white)
        c = r.campaign
        assert (c.rotor.rotation, c.azimuths_per_rev, c.rotor.blade_count, len(c.markers)) == (
            rotation,
            n_az,
            blades,
            markers,
        )
        k1 = r.calibration.left.dist[0]
        assert (abs(k1) < 0.1) if dist == "mild" else (abs(k1) > 0.2)
        assert r.rig.distance_mm == distance
    assert full.calibration.baseline_mm == pytest.approx(baseline, abs=1e-9)
    # The paper preset is Table 1 at 100 revolutions, the small one five states at 2.
    assert len(full.states) == 15 and full.options.revolutions == 100
    assert [s.label for s in small.states] == [
        "50rpm-col0",
        "750rpm-col0",
        "750rpm-col4-down",
        "750rpm-col4-down-cyc1.0",
        "750rpm-col8",
    ]
    assert small.options.revolutions == 2 and small.rig.calibration_pairs == 12
    assert zoo_rig(name, "small", revolutions=3).options.revolutions == 3
    if name != "paper":
        # Small is the same field and geometry at a smaller image: the same hub transform
        # and baseline, focal length in proportion to the width (to 0.1 %: whole pixels).
        np.testing.assert_allclose(full.hub_to_rig[0], small.hub_to_rig[0], atol=0)
        np.testing.assert_allclose(full.calibration.T_array, small.calibration.T_array, atol=0)
        ratio = small.rig.width / full.rig.width
        assert small.calibration.left.K[0][0] / full.calibration.left.K[0][0] == pytest.approx(ratio)
        assert small.name == f"synth-{name}-small" and full.name == f"synth-{name}-paper"


def test_the_paper_rig_is_todays_presets() -> None:
    for size in ("paper", "small"):
        a, b = zoo_rig("paper", size), SyntheticRig.from_preset(size)
        assert a.name == b.name and a.rig == b.rig and a.rotor == b.rotor and a.states == b.states
    assert zoo_rig("paper", "small").calibration.baseline_mm == pytest.approx(2000.0)


@pytest.mark.parametrize("name", [n for n in NAMES if n != "paper"])
def test_each_field_holds_the_disk_by_the_rule(name: str) -> None:
    # field_mm is written out in zoo.py; it must stay the fitted one (the disk, flapped
    # -40..170 mm, 1.5 % of the shorter side inside both images), rounded up to 10 mm.
    z = RIGS[name]
    assert z.rig.field_mm == fitted_field(z.rig, z.rotor)
    # Calibration target pitches follow the field (the paper's 180 mm squares in 4.6 m).
    s = min(z.rig.field_mm, z.rig.field_height_mm) / 4600.0
    assert z.rig.chessboard.pitch_mm == round(180.0 * s)


@pytest.mark.parametrize("name", NAMES)
def test_markers_fit_on_the_blade(name: str) -> None:
    # A marker on the quarter-chord line must stay 4 mm inside the leading edge (a
    # quarter chord, 32.5 mm, from the line), leave gaps of at least 0.4 diameters to its
    # neighbours and start outside the blade root; the outermost is at 2040 mm, the flap
    # model's tuning radius.
    r = RIGS[name].rotor
    assert r.marker_diameter_mm / 2 + 4.0 <= 0.25 * r.chord_mm
    assert r.marker_pitch_mm >= 1.4 * r.marker_diameter_mm
    assert r.first_marker_radius_mm - r.marker_diameter_mm / 2 > r.root_radius_mm
    assert r.marker_radii_mm()[-1] == pytest.approx(2040.0)


# -- geometry of the shapes --------------------------------------------------------------------


def test_baseline_directions() -> None:
    # X_right = R X_left + T: T is minus the right camera's centre in its own frame.
    t = {n: zoo_rig(n).calibration.T_array for n in NAMES}
    for n in ("paper", "far-cross", "parallel", "above", "oblique", "near-cross"):
        assert t[n][0] < 0 and abs(t[n][0]) > 5 * abs(t[n][1]), n
    assert t["swapped"][0] > 0 and abs(t["swapped"][0]) > 5 * abs(t["swapped"][1])
    # Vertical: the right camera below the left one in image terms (its +y): T[1] < 0.
    assert abs(t["vertical"][1]) > abs(t["vertical"][0]) and t["vertical"][1] < 0
    assert abs(t["above-oblique"][1]) > abs(t["above-oblique"][0]) and t["above-oblique"][1] > 0


def test_where_the_optical_axes_cross() -> None:
    # far-cross: 950 mm / tan 6 deg = 9039 mm, 2.009 times the 4500 mm to the hub; the right camera's 0.25 deg mounting pitch makes the axes skew by about
    # 9 m x 0.25 deg = 40 mm, moving the closest approach by far less than the 1 % allowed.
    far = zoo_rig("far-cross")
    s, gap = optical_axes_closest(far)
    assert s / far.geometry.hub_to_base[1][2] == pytest.approx(2.0, abs=0.03)
    assert gap < 60.0
    # Only the right camera is toed in: the left one looks along base z.
    np.testing.assert_allclose(far.geometry.base_to_left[0], np.eye(3), atol=1e-15)
    # Crossing at the hub (both toed in to it): within 2 % of the hub's distance. With a
    # vertical baseline the right camera's 0.25 deg mounting pitch is a toe-in error:
    # 5000 mm x 0.25 / 15.9 deg of convergence moves the crossing by 80 mm (1.6 %).
    for n in ("paper", "vertical", "above", "oblique", "swapped", "above-oblique"):
        r = zoo_rig(n)
        s, gap = optical_axes_closest(r)
        assert s == pytest.approx(r.rig.distance_mm, rel=0.02), n
    # near-cross: crossing at 3 m, in front of the rotor at 5 m.
    s, _ = optical_axes_closest(zoo_rig("near-cross"))
    assert s == pytest.approx(3000.0, rel=0.01)
    # parallel: the axes differ only by the right camera's mounting errors (0.43 deg).
    r = zoo_rig("parallel").calibration.R_array
    assert math.degrees(math.acos(min(1.0, r[2, 2]))) < 0.5


def test_oblique_views_and_depth() -> None:
    for n, angle in (("oblique", 40.0), ("above-oblique", 35.0)):
        r = zoo_rig(n)
        z_rig = r.hub_to_rig[0][:, 2]
        # The shaft's line is that far from the left camera's axis (toe-in adds < 9 deg).
        view = math.degrees(math.acos(abs(float(z_rig[2]))))
        assert view == pytest.approx(angle, abs=9.0), n
    # Depth varies strongly over the oblique rig's disk: the tip circle spans > 2.5 m.
    r = zoo_rig("oblique")
    a = np.linspace(0, 2 * math.pi, 72, endpoint=False)
    tip = np.column_stack([2100 * np.cos(a), 2100 * np.sin(a), np.zeros_like(a)])
    depth = (tip @ r.hub_to_rig[0].T + r.hub_to_rig[1])[:, 2]
    assert depth.max() - depth.min() > 2500.0


def test_hub_z_is_the_thrust_side() -> None:
    # Hub +Z points away from cameras below the rotor and towards cameras above it.
    for n in NAMES:
        r = zoo_rig(n)
        rh, th = r.hub_to_rig
        c_l, c_r = camera_centres(r)
        towards = float(rh[:, 2] @ ((c_l + c_r) / 2 - th))
        assert (towards > 0) == (r.rig.viewpoint == "above"), n
        np.testing.assert_allclose(rh @ rh.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rh) == pytest.approx(1.0, abs=1e-12)


# -- truth of frames, for every rig at small size ----------------------------------------------


def marker_sizes_px(outlines: np.ndarray) -> np.ndarray:
    """Equal-area diameters (M,) px of projected marker outlines (M, K, 2)."""
    return np.array([2.0 * math.sqrt(polygon_centroid(o)[1] / math.pi) for o in outlines])


def test_markers_are_in_both_images_and_large_enough(rig: SyntheticRig) -> None:
    w, h = rig.rig.image_size
    smallest = math.inf
    for label, az in sample_frames(rig):
        st = rig.state(label)
        t = rig.frame_truth(st, 0, az)
        assert t.visible_left.all() and t.visible_right.all(), (label, az)
        for uv in (t.uv_left, t.uv_right, t.centroid_left, t.centroid_right):
            assert np.all((uv >= 2) & (uv <= [w - 3, h - 3]))
        for side in ("left", "right"):
            smallest = min(smallest, float(marker_sizes_px(rig.marker_outlines(st, 0, az, side)).min()))
    bound = PAPER_SMALL_MIN_MARKER_PX if name_of(rig) == "paper" else MIN_MARKER_PX
    assert smallest >= bound


def test_frame_truth_is_consistent(rig: SyntheticRig) -> None:
    # As tests/unit/synth/test_truth.py for the paper rig, for every rig: hub and rig
    # centres are one point (1e-9 mm), uv project them through the TRUE calibration
    # (1e-9 px), normals are unit and face both cameras, flap is hub Z minus the
    # reference model's (1e-9 mm), and a measured state departs from the model only by
    # its revolution's scatter (< 6 mm).
    st = rig.state(MEASUREMENT)
    cal = rig.calibration
    rh, th = rig.hub_to_rig
    c_l, c_r = camera_centres(rig)
    z_ref = (
        rig.flap.reference_tip_mm * rig.marker_arc / (rig.flap.tuning_radius_mm - rig.rotor.hinge_offset_mm)
    )
    for az in (0, rig.rotor.azimuths_per_rev // 3):
        t = rig.frame_truth(st, 1, az)
        np.testing.assert_allclose(t.centre_hub_mm @ rh.T + th, t.centre_rig_mm, atol=1e-9)
        np.testing.assert_allclose(project_points(t.centre_rig_mm, cal.left), t.uv_left, atol=1e-9)
        right = t.centre_rig_mm @ cal.R_array.T + cal.T_array
        np.testing.assert_allclose(project_points(right, cal.right), t.uv_right, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(t.normal_rig, axis=1), 1.0, atol=1e-12)
        for c in (c_l, c_r):
            assert np.all(np.einsum("ij,ij->i", t.normal_rig, c - t.centre_rig_mm) > 0)
        np.testing.assert_allclose(t.flap_mm, t.centre_hub_mm[:, 2] - z_ref, atol=1e-9)
        assert np.abs(t.flap_mm - rig.true_flap_mm(st, az)).max() < 6.0
        # Flap at 8 deg is large and positive (up, the thrust side): 90-150 mm at the tip.
        assert 90.0 < t.flap_mm[-1] < 150.0


def test_rotation_sense_and_azimuths(rig: SyntheticRig) -> None:
    # Azimuth 0: blade 0 along hub +X; one azimuth step later it is 360/n further in the
    # direction of rotation, seen from +Z: +angle for ccw, -angle for cw (trigger jitter
    # and lag scatter blur it by < 0.1 deg).
    n = rig.rotor.azimuths_per_rev
    step = 360.0 / n * (1 if rig.rotor.rotation == "ccw" else -1)
    for az in (0, 1):
        c = rig.frame_truth(rig.reference, 0, az).centre_hub_mm
        angle = np.degrees(np.arctan2(c[:, 1], c[:, 0]))
        np.testing.assert_allclose(angle, az * step, atol=0.1)
        np.testing.assert_allclose(np.hypot(c[:, 0], c[:, 1]), rig.marker_radii, atol=0.01)


def test_reference_circles_give_the_shaft_axis(rig: SyntheticRig) -> None:
    # METHOD.md step 5 on the noise-free reference: the plane of a marker's revolution has
    # the hub Z axis as its normal (1e-9) and its centroid on the axis.
    from flapscope.synth.blade import surface_frames

    r_h, t_h = rig.hub_to_rig
    n = rig.rotor.azimuths_per_rev
    pts = np.array(
        [
            surface_frames(rig.rotor, rig.basis, rig.model_shape(rig.reference, a), rig.marker_arc).point
            for a in range(n)
        ]
    )
    p = pts[:, -1] @ r_h.T + t_h
    centroid = p.mean(axis=0)
    normal = np.linalg.svd(p - centroid)[2][2]
    normal *= np.sign(normal @ r_h[:, 2])
    np.testing.assert_allclose(normal, r_h[:, 2], atol=1e-9)
    np.testing.assert_allclose((r_h.T @ (centroid - t_h))[:2], 0.0, atol=1e-6)


def test_calibration_targets_are_inside_both_images_and_cover_them(rig: SyntheticRig) -> None:
    # Every pose keeps the whole board 12 px inside both images; together the boards'
    # points span at least half of each image's width and height in each camera (measured
    # 56-70 % and 62-70 %; the paper rig: 72 % and 63 %).
    w, h = rig.rig.image_size
    uv: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    for i in range(rig.rig.calibration_pairs):
        c = rig.calibration_truth(i)
        assert c.visible, i
        uv["left"].append(c.uv_left)
        uv["right"].append(c.uv_right)
    for side, pts in uv.items():
        a = np.vstack(pts)
        assert np.ptp(a[:, 0]) > 0.5 * w and np.ptp(a[:, 1]) > 0.5 * h, side


def test_distortion_is_opencvs_and_monotone(rig: SyntheticRig) -> None:
    # The 5-coefficient model is OpenCV's (projectPoints agrees with our distortion to
    # 1e-9 px), its radial curve rises (slope >= 0.5) out to 1.2 x the image corners'
    # radius, and Newton's undistortion of the corners and edge midpoints is exact (1e-9
    # px) even for the strong lenses.
    w, h = rig.rig.image_size
    u = np.array([0.0, w - 1, 0.0, w - 1, (w - 1) / 2, 0.0, w - 1, (w - 1) / 2])
    v = np.array([0.0, 0.0, h - 1, h - 1, 0.0, (h - 1) / 2, (h - 1) / 2, h - 1])
    for cam in (rig.geometry.left, rig.geometry.right):
        x, y = pixel_rays(u, v, cam)
        uv = project_points(np.column_stack([x, y, np.ones_like(x)]), cam)
        np.testing.assert_allclose(uv, np.column_stack([u, v]), atol=1e-9)
        xd, _ = distort_normalized(x, y, cam.dist_array)
        k = cam.K_array
        np.testing.assert_allclose(k[0, 0] * xd + k[0, 2], u, atol=1e-9)
        k1, k2, _, _, k3 = cam.dist
        r = np.linspace(0.0, 1.2 * float(np.hypot(x, y).max()), 500)
        assert (1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6).min() >= 0.5


# -- rendered images ---------------------------------------------------------------------------


def bright_blob_centroid(
    img: np.ndarray, centre: np.ndarray, radius_px: float, threshold: float
) -> np.ndarray:
    """Centroid (x, y) of the pixels above ``threshold`` within ``radius_px`` of ``centre``."""
    x0, y0 = (np.floor(centre - radius_px)).astype(int)
    x1, y1 = (np.ceil(centre + radius_px) + 1).astype(int)
    ys, xs = np.mgrid[y0:y1, x0:x1].astype(float)
    sub = img[y0:y1, x0:x1].astype(float)
    mask = (sub > threshold) & ((xs - centre[0]) ** 2 + (ys - centre[1]) ** 2 <= radius_px**2)
    return np.array([xs[mask].mean(), ys[mask].mean()])


def count_components(mask: np.ndarray, min_area: int) -> int:
    _, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return int(np.sum(stats[1:, cv2.CC_STAT_AREA] >= min_area))


def dark_runs_on_circle(
    img: np.ndarray, rig: SyntheticRig, side: str, radius_mm: float, threshold: float
) -> int:
    """How many separate dark runs the image shows along the hub circle of ``radius_mm``."""
    a = np.linspace(0.0, 2.0 * math.pi, 1440, endpoint=False)
    ring = np.column_stack([radius_mm * np.cos(a), radius_mm * np.sin(a), np.zeros_like(a)])
    rh, th = rig.hub_to_rig
    r, t = rig.geometry.rig_to_camera(side)
    uv = project_points((ring @ rh.T + th) @ r.T + t, rig.geometry.camera(side))
    dark = img[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)] < threshold
    return int(np.sum(dark & ~np.roll(dark, 1)))


def test_rendered_markers_are_where_the_truth_says(rig: SyntheticRig) -> None:
    # Noise-free, no blur: the frame minus the same frame with every marker painted at the
    # blade's level is each marker's own light, coverage x (218 - 28) DN, whatever the
    # blade edge or background beside it; its centroid in a window round each marker is
    # the rendered disk's area centroid, which must be the truth's within 0.02 px
    # (measured < 0.01 px: 16 x 16 sub-samples at the edges; a convention error, such as
    # a half-pixel shift or the cameras swapped, is 0.5 px or more).
    st = rig.state(MEASUREMENT)
    painted = SyntheticRig(
        dataclasses.replace(rig.rig, underexposed_factor=0.0), rig.rotor, rig.flap, rig.states, seed=rig.seed
    )
    ids = tuple(int(i) for i in rig.marker_ids)
    frame = rig.render_frame(st, 0, 3, noise=False, blur=False)
    blank = painted.render_frame(st, 0, 3, noise=False, blur=False, underexposed=ids)
    t: FrameTruth = frame.truth
    for side in ("left", "right"):
        diff = getattr(frame, side).astype(float) - getattr(blank, side).astype(float)
        cents = getattr(t, f"centroid_{side}")
        outlines = rig.marker_outlines(st, 0, 3, side)
        for j in range(len(t.marker_ids)):
            o = outlines[j]
            x0, y0 = np.floor(o.min(axis=0)).astype(int) - 2
            x1, y1 = np.ceil(o.max(axis=0)).astype(int) + 3
            ys, xs = np.mgrid[y0:y1, x0:x1].astype(float)
            w = diff[y0:y1, x0:x1]
            c = np.array([(w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()])
            np.testing.assert_allclose(c, cents[j], atol=0.02)


def test_written_images_show_the_markers_and_blades(rig: SyntheticRig) -> None:
    # With noise and blur (what a campaign writes); levels are on the 8-bit scale times
    # the rig's gain: markers 218 DN, blades 28, background 70-117.
    # - round each true marker centroid is a bright blob (> 170 DN) whose pixels' centroid
    #   is within 0.35 px of it (a 9-20 px disk cut at a threshold: measured <= 0.23 px);
    # - the image holds exactly as many bright blobs as the rig has markers (no glints);
    # - a hub circle between the first two markers crosses as many dark blades as the
    #   rotor has (the reference is nearly flat, so the circle lies on the blades).
    gain = rig.rig.gain
    frame = rig.render_frame(rig.state(MEASUREMENT), 0, 3)
    t: FrameTruth = frame.truth
    f = rig.geometry.left.K[0][0]
    for side in ("left", "right"):
        img = getattr(frame, side)
        assert img.dtype == (np.uint16 if rig.rig.bit_depth == 16 else np.uint8)
        cents = getattr(t, f"centroid_{side}")
        for j in range(len(t.marker_ids)):
            r_px = 0.5 * rig.rotor.marker_diameter_mm * f / t.centre_rig_mm[j, 2] + 1.5
            c = bright_blob_centroid(img, cents[j], r_px, 170.0 * gain)
            np.testing.assert_allclose(c, cents[j], atol=0.35)
        assert count_components(img > 170.0 * gain, 3) == rig.rotor.marker_count
    ref = rig.render_frame(rig.reference, 0, 1)
    r_mid = rig.rotor.first_marker_radius_mm + rig.rotor.marker_pitch_mm / 2
    level = (rig.rig.blade_dn + rig.rig.sky_dn * (1 - rig.rig.sky_vignetting)) / 2 * gain
    for side in ("left", "right"):
        assert dark_runs_on_circle(getattr(ref, side), rig, side, r_mid, level) == rig.rotor.blade_count


@pytest.mark.parametrize("name", [n for n in NAMES if SPEC[n][2] == 16])
def test_sixteen_bit_images_use_their_range_and_scale_the_noise(name: str) -> None:
    # The PNG is 16-bit, values within 0..white_level, markers near 218/255 of it (so not
    # 8-bit values in a 16-bit container). Noise in the background follows the same
    # electrons: sigma = sqrt(g v 255 / full_well + (g read)^2) in image units, with
    # g = white_level / 255 (quantisation adds 1/12); 10,000 pixels know sigma to 1 %.
    rig = zoo_rig(name)
    white = rig.rig.white_level
    st = rig.state(MEASUREMENT)
    noisy = rig.render_frame(st, 0, 0)
    png = encode_png(noisy.left)
    img = decode_image(png, "left.png")
    assert img.dtype == np.uint16 and np.array_equal(img, noisy.left)
    assert int(img.max()) <= white and int(img.max()) > 0.8 * white * 218 / 255
    clean = rig.render_frame(st, 0, 0, noise=False).left.astype(float)
    patch = (slice(8, 108), slice(8, 108))
    g = rig.rig.gain
    level = clean[patch].mean()
    expected = math.sqrt(g * level * 255.0 / rig.rig.full_well_e + (g * rig.rig.read_noise_dn) ** 2 + 1 / 12)
    assert (noisy.left[patch].astype(float) - clean[patch]).std() == pytest.approx(expected, rel=0.08)
    # Calibration images are 16-bit too, the board's white near 205/255 of the white level.
    left, _, _ = rig.render_calibration_pair(0)
    assert left.dtype == np.uint16 and WHITE_DN / 255 * white * 0.9 < np.percentile(left, 99.5) <= white


def test_a_rig_above_sees_the_upper_surface_and_flap_comes_towards_it() -> None:
    # Markers face the cameras (normal . (camera - centre) > 0, checked for every rig
    # above), hub +Z points at them (test_hub_z_is_the_thrust_side), so a flapping blade
    # comes nearer: its tip marker's distance to the left camera at 8 deg is less than in
    # the reference by nearly its flap (cosine of the view's angle to the shaft >= 0.75).
    for n in ("above", "above-oblique"):
        rig = zoo_rig(n)
        rh, _ = rig.hub_to_rig
        for az in (0, 5):
            ref = rig.frame_truth(rig.reference, 0, az)
            meas = rig.frame_truth(rig.state(MEASUREMENT), 0, az)
            # Facing the cameras means facing hub +Z: the upper surface.
            assert np.all(ref.normal_rig @ rh[:, 2] > 0.95)
            closer = np.linalg.norm(ref.centre_rig_mm[-1]) - np.linalg.norm(meas.centre_rig_mm[-1])
            assert closer > 0.75 * (meas.flap_mm[-1] - ref.flap_mm[-1])
    for n in ("paper", "oblique"):
        rig = zoo_rig(n)
        t = rig.frame_truth(rig.reference, 0, 0)
        assert np.all(t.normal_rig @ rig.hub_to_rig[0][:, 2] < -0.95)  # the lower surface


# -- written campaigns and the command --------------------------------------------------------


def tiny(name: str, seed: int = 0) -> SyntheticRig:
    """Zoo rig ``name`` cut down for speed: its small size at a quarter of the pixels, two
    states, 6 azimuths, one revolution, one calibration pair."""
    full = zoo_rig(name, "small", seed=seed)
    w, h = full.rig.image_size
    rig = dataclasses.replace(full.rig, image_size=(w // 2, h // 2), calibration_pairs=1)
    rotor = dataclasses.replace(full.rotor, azimuths_per_rev=6)
    states = (full.reference, full.state(MEASUREMENT))
    options = dataclasses.replace(full.options, revolutions=1)
    return SyntheticRig(rig, rotor, full.flap, states, seed=seed, name=full.name, options=options)


def test_a_written_zoo_campaign_is_deterministic_and_true(tmp_path: Path) -> None:
    # The 16-bit rig above the rotor, written with 1 and 2 workers: the same bytes; it
    # validates; its PNGs are 16-bit; calibration.json and truth/rig.json hold the rig's
    # true calibration and hub transform.
    a, b = tmp_path / "a", tmp_path / "b"
    write_campaign(a, preset="small", revolutions=None, seed=4, workers=1, rig=tiny("above", 4))
    write_campaign(b, preset="small", revolutions=None, seed=4, workers=2, rig=tiny("above", 4))
    fa = {p.relative_to(a).as_posix(): p.read_bytes() for p in sorted(a.rglob("*")) if p.is_file()}
    fb = {p.relative_to(b).as_posix(): p.read_bytes() for p in sorted(b.rglob("*")) if p.is_file()}
    assert sorted(fa) == sorted(fb) and [k for k in fa if fa[k] != fb[k]] == []
    assert main(["validate", str(a)]) == 0
    img = decode_image(fa["calib/left_00.png"], "calib")
    frame = decode_image(fa["sessions/750rpm-col8/left/r0000_a00.png"], "frame")
    assert img.dtype == np.uint16 and frame.dtype == np.uint16
    rig = tiny("above", 4)
    cal = json.loads(fa["calibration.json"])
    np.testing.assert_allclose(cal["T"], rig.calibration.T_array, atol=1e-9)
    truth = json.loads(fa["truth/rig.json"])
    np.testing.assert_allclose(truth["hub_to_rig"]["R"], rig.hub_to_rig[0], atol=1e-12)
    np.testing.assert_allclose(truth["hub_to_rig"]["t_mm"], rig.hub_to_rig[1], atol=1e-9)
    assert truth["config"]["rig"]["viewpoint"] == "above" and truth["campaign"] == "synth-above-small"


def test_cli_renders_a_named_rig(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import flapscope.synth.zoo as zoo

    asked: list[tuple[str, str]] = []

    def fake(
        name: str, preset: str = "small", *, seed: int = 0, revolutions: int | None = None
    ) -> SyntheticRig:
        asked.append((name, preset))
        return tiny(name, seed)

    monkeypatch.setattr(zoo, "zoo_rig", fake)
    out = tmp_path / "cli"
    argv = [
        "synth",
        "campaign",
        str(out),
        "--rig",
        "swapped",
        "--preset",
        "small",
        "--quiet",
        "--workers",
        "1",
    ]
    assert main(argv) == 0
    assert asked == [("swapped", "small")]
    assert "rig swapped, preset small" in capsys.readouterr().out
    camp = json.loads((out / "campaign.json").read_text())
    assert camp["name"] == "synth-swapped-small" and camp["rotor"]["blade_count"] == 5
    assert json.loads((out / "calibration.json").read_text())["T"][0] > 0
    with pytest.raises(SystemExit):
        main(["synth", "campaign", str(tmp_path / "x"), "--rig", "nope"])
