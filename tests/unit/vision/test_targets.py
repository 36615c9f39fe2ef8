"""Target detection: object-point layouts, canonical order, corners against rendered truth,
and every real photograph of ../shared/data found with the grid size its SOURCES.md gives."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from support.photos import ACIRCLES, ACIRCLES_GRIDS, CHESS, CHESS_IDS, CIRCLES, gray

from flapscope.formats import Target
from flapscope.formats.images import Image
from flapscope.vision import targets
from flapscope.vision.targets import (
    TargetMiss,
    TargetPoints,
    canonical_order,
    find_target,
    symmetric_orders,
    target_object_points,
)


def render_chessboard(
    H: NDArray[np.float64], target: Target, size: tuple[int, int], *, samples: int = 37, blur_px: float = 1.0
) -> NDArray[np.uint8]:
    """A chessboard seen through homography H (board mm -> image px), box-filtered over
    ``samples`` points a pixel, then blurred: inner corner (c, r) lies at (c, r) x pitch, the
    squares run one square past the outer corners, the ground around is white.

    The samples form an n-rooks pattern (every sample its own column and row), so that an
    edge along x or y moves the pixel value in steps of 1/samples px, not 1/sqrt(samples)
    as a square grid of samples would (0.08 px of corner error on a face-on board)."""
    w, h = size
    k = np.arange(samples)
    dx = (k + 0.5) / samples - 0.5
    dy = ((k * 14) % samples + 0.5) / samples - 0.5  # 14 is coprime with 37: a permutation
    X = np.arange(w)[None, :, None] + dx[None, None, :]
    Y = np.arange(h)[:, None, None] + dy[None, None, :]
    X, Y = np.broadcast_arrays(X, Y)
    Hi = np.linalg.inv(H)
    den = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
    u = np.floor((Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / den / target.pitch_mm)
    v = np.floor((Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / den / target.pitch_mm)
    inside = (u >= -1) & (u <= target.columns - 1) & (v >= -1) & (v <= target.rows - 1)
    black = inside & ((u + v) % 2 == 0)
    img = np.where(black, 30.0, 220.0).mean(axis=2)
    img = cv2.GaussianBlur(img, (0, 0), blur_px)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def board_homography(
    target: Target, rvec: tuple[float, float, float], distance_mm: float
) -> NDArray[np.float64]:
    K = np.array([[600.0, 0.0, 240.0], [0.0, 600.0, 180.0], [0.0, 0.0, 1.0]])
    R, _ = cv2.Rodrigues(np.array(rvec, dtype=np.float64))
    centre = np.array([(target.columns - 1) / 2, (target.rows - 1) / 2, 0.0]) * target.pitch_mm
    t = np.array([0.0, 0.0, distance_mm]) - R @ centre
    return K @ np.column_stack([R[:, 0], R[:, 1], t])  # type: ignore[no-any-return]


def project(H: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
    q = H @ np.column_stack([points[:, :2], np.ones(len(points))]).T
    return (q[:2] / q[2]).T  # type: ignore[no-any-return]


def test_object_points_follow_opencv_layouts() -> None:
    chess = target_object_points(Target("chessboard", 3, 2, 25.0))
    assert chess.tolist() == [[0, 0, 0], [25, 0, 0], [50, 0, 0], [0, 25, 0], [25, 25, 0], [50, 25, 0]]
    # OpenCV's asymmetric grid: ((2 c + r mod 2) s, r s, 0), s = the pitch.
    acircles = target_object_points(Target("acircles", 2, 3, 10.0))
    assert acircles.tolist() == [[0, 0, 0], [20, 0, 0], [10, 10, 0], [30, 10, 0], [0, 20, 0], [20, 20, 0]]


def test_symmetric_orders_are_the_targets_symmetries() -> None:
    # A rectangular chessboard: the 4 relabellings of a rectangle; a square grid: all 8;
    # an asymmetric grid with an odd number of rows: only the flip of the rows.
    assert len(symmetric_orders(target_object_points(Target("chessboard", 9, 6, 1.0)), 9, 6)) == 4
    assert len(symmetric_orders(target_object_points(Target("circles", 7, 7, 1.0)), 7, 7)) == 8
    odd = symmetric_orders(target_object_points(Target("acircles", 4, 11, 1.0)), 4, 11)
    assert len(odd) == 2
    even = symmetric_orders(target_object_points(Target("acircles", 4, 10, 1.0)), 4, 10)
    assert len(even) == 2 and even[1].tolist() == list(range(39, -1, -1))


@pytest.mark.parametrize("roll_deg", [-150.0, -100.0, -30.0, 0.0, 40.0, 95.0, 170.0])
def test_canonical_order_undoes_any_symmetric_relabelling(roll_deg: float) -> None:
    """Whatever relabelling a detector returns, the canonical order is the same one."""
    target = Target("circles", 5, 5, 10.0)
    obj = target_object_points(target)
    H = board_homography(target, (0.2, -0.1, np.radians(roll_deg)), 500.0)
    img = project(H, obj)
    orders = [perm[canonical_order(img[perm], obj, 5, 5)] for perm in symmetric_orders(obj, 5, 5)]
    assert all(o.tolist() == orders[0].tolist() for o in orders)
    grid = img[orders[0]].reshape(5, 5, 2)
    row = grid[0, -1] - grid[0, 0]
    assert abs(np.degrees(np.arctan2(row[1], row[0]))) <= 45.0 + 1e-6  # rows run within 45 deg of +x


@pytest.mark.parametrize("rvec", [(0.0, 0.0, 0.0), (0.35, -0.25, 0.2), (-0.4, 0.3, -0.3)])
def test_chessboard_corners_match_rendered_truth(rvec: tuple[float, float, float]) -> None:
    """Corners of a rendered board (37 samples a pixel, 1 px blur, 8 bit) within 0.05 px RMS
    of the exact projections: the budget the synthetic rig's tests give OpenCV's corners."""
    target = Target("chessboard", 9, 6, 30.0)
    H = board_homography(target, rvec, 1100.0)
    image = render_chessboard(H, target, (480, 360))
    found = find_target(image, target)
    assert isinstance(found, TargetPoints), found
    truth = project(H, found.object_points)
    err = np.linalg.norm(found.image_points - truth, axis=1)
    assert float(np.sqrt(np.mean(err**2))) < 0.05, f"RMS {np.sqrt(np.mean(err**2)):.4f} px"
    assert err.max() < 0.15


def test_sixteen_bit_images_are_found_like_eight_bit() -> None:
    target = Target("chessboard", 9, 6, 30.0)
    H = board_homography(target, (0.2, 0.1, 0.0), 1100.0)
    image8 = render_chessboard(H, target, (480, 360))
    image16 = (image8.astype(np.uint16) * 40 + 1000).astype(np.uint16)
    a, b = find_target(image8, target), find_target(image16, target)
    assert isinstance(a, TargetPoints) and isinstance(b, TargetPoints)
    # The 16-bit image is stretched back to 8 bit: the same pixels up to rounding.
    assert np.abs(a.image_points - b.image_points).max() < 0.02


def test_a_target_that_is_not_there_is_a_miss_with_a_reason() -> None:
    blank = np.full((240, 320), 128, np.uint8)
    miss = find_target(blank, Target("chessboard", 9, 6, 25.0))
    assert isinstance(miss, TargetMiss) and "not found" in miss.reason and "9x6" in miss.reason
    miss = find_target(blank, Target("acircles", 4, 11, 25.0))
    assert isinstance(miss, TargetMiss) and "asymmetric circle grid of 4x11 not found" in miss.reason


def test_a_wrong_grid_size_is_a_miss() -> None:
    image = gray(CHESS / "left01.jpg")
    assert isinstance(find_target(image, Target("chessboard", 8, 6, 1.0)), TargetMiss)


def test_all_26_chessboard_photos_are_found() -> None:
    target = Target("chessboard", 9, 6, 1.0)
    for side in ("left", "right"):
        for i in CHESS_IDS:
            found = find_target(gray(CHESS / f"{side}{i}.jpg"), target)
            assert isinstance(found, TargetPoints), f"{side}{i}: {found}"
            assert found.image_points.shape == (54, 2)
            assert "cornerSubPix" in found.method


def test_all_14_symmetric_grid_photos_are_found_with_7x7() -> None:
    target = Target("circles", 7, 7, 1.0)
    sizes = set()
    for i in range(1, 15):
        image = gray(CIRCLES / f"circles{i}.png")
        sizes.add(image.shape)
        found = find_target(image, target)
        assert isinstance(found, TargetPoints), f"circles{i}: {found}"
        assert found.image_points.shape == (49, 2)
    assert (2602, 3908) in sizes  # the large photo is among them


@pytest.mark.parametrize("index", [1, 2])
def test_symmetric_grid_centres_are_opencvs_stored_centres(index: int) -> None:
    """Same centres as OpenCV's reference files, up to the float32 they are stored in."""
    fs = cv2.FileStorage(str(CIRCLES / "reference" / f"circles_corners{index}.dat"), cv2.FILE_STORAGE_READ)
    reference = fs.getNode("corners").mat().reshape(-1, 2).astype(np.float64)
    fs.release()
    found = find_target(gray(CIRCLES / f"circles{index}.png"), Target("circles", 7, 7, 1.0))
    assert isinstance(found, TargetPoints)
    nearest = np.linalg.norm(found.image_points[:, None] - reference[None], axis=2).min(axis=1)
    assert nearest.max() < 1e-3


@pytest.mark.parametrize("index", sorted(ACIRCLES_GRIDS))
def test_asymmetric_grid_photos_are_found_with_their_sizes(index: int) -> None:
    cols, rows = ACIRCLES_GRIDS[index]
    found = find_target(gray(ACIRCLES / f"acircles{index}.png"), Target("acircles", cols, rows, 1.0))
    assert isinstance(found, TargetPoints), f"acircles{index}: {found}"
    assert found.image_points.shape == (cols * rows, 2)
    assert found.grid == (cols, rows)


def test_refine_hook_replaces_the_blob_centres() -> None:
    image = gray(ACIRCLES / "acircles4.png")
    target = Target("acircles", 5, 5, 1.0)
    plain = find_target(image, target)
    seen: list[NDArray[np.float64]] = []

    def shift(img: Image, approx: NDArray[np.float64]) -> NDArray[np.float64]:
        assert img is image
        seen.append(approx.copy())
        return approx + 0.25

    refined = find_target(image, target, refine=shift)
    assert isinstance(plain, TargetPoints) and isinstance(refined, TargetPoints)
    assert len(seen) == 1 and seen[0].shape == (25, 2)
    assert np.allclose(refined.image_points, plain.image_points + 0.25)
    assert refined.method.endswith("refined centres")


def test_a_refiner_that_fails_makes_a_miss() -> None:
    image = gray(ACIRCLES / "acircles4.png")

    def broken(img: Image, approx: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.full_like(approx, np.nan)

    miss = find_target(image, Target("acircles", 5, 5, 1.0), refine=broken)
    assert isinstance(miss, TargetMiss) and "refinement failed" in miss.reason


def test_a_large_image_is_searched_at_reduced_scale_and_refined_at_full(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A photo enlarged 3 times (1920 x 1440, past the 1400 px search size) gives, within
    0.01 px, the corners that a search of the full image gives: the reduced-scale search only
    seeds cornerSubPix, which works on the full image."""
    big = cv2.resize(gray(CHESS / "left03.jpg"), None, fx=3.0, fy=3.0, interpolation=cv2.INTER_CUBIC)
    target = Target("chessboard", 9, 6, 1.0)
    reduced = find_target(big, target)
    monkeypatch.setattr(targets, "_CHESSBOARD_SEARCH_MAX_PX", 10_000)
    full = find_target(big, target)
    assert isinstance(reduced, TargetPoints) and isinstance(full, TargetPoints)
    assert np.abs(reduced.image_points - full.image_points).max() < 0.01
