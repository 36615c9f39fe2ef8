"""Our circle centres on the real asymmetric-grid photos (../shared/data, SOURCES.md).

One camera is calibrated (cv2.calibrateCamera) from the 9 views twice: with OpenCV's own
findCirclesGrid centres and with ours (refine_circle_centres, dark circles, seeded and
ordered by findCirclesGrid). SOURCES.md gives OpenCV's RMS as about 0.25 px.

What these photos allow: every sub-pixel estimator we tried (soft moments, plain moments,
the paper's edge ellipse, a blurred-ellipse fit, with or without the perspective-bias
correction) lands within 1 % of OpenCV's 0.2496 px: the calibration's residual is set by
the photos and the lens model, not by the centres. The test asserts that ours are no worse
than OpenCV's beyond that 1 % and that both find the same circles (within 0.3 px).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flapscope.vision.centres import refine_circle_centres

DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "opencv_acircles_grid"
GRIDS = {1: (7, 13), 2: (7, 13), 3: (7, 13), 4: (5, 5), 5: (5, 5), 6: (5, 5), 7: (3, 9), 8: (3, 9), 9: (3, 9)}


@pytest.fixture(scope="module")
def views() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for k, (cols, rows) in GRIDS.items():
        img = cv2.imread(str(DATA / f"acircles{k}.png"), cv2.IMREAD_GRAYSCALE)
        assert img is not None, f"acircles{k}.png missing"
        ok, c = cv2.findCirclesGrid(img, (cols, rows), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
        assert ok, f"acircles{k}.png: grid not found"
        obj = np.array([[2 * j + i % 2, i, 0] for i in range(rows) for j in range(cols)], dtype=np.float32)
        out.append((img, c.reshape(-1, 2).astype(np.float64), obj))
    return out


def _rms(views: list, centres: list[np.ndarray]) -> float:
    obj = [v[2] for v in views]
    pts = [c.astype(np.float32) for c in centres]
    return float(cv2.calibrateCamera(obj, pts, (640, 480), None, None)[0])


def test_calibration_from_our_centres_no_worse_than_opencvs(views: list) -> None:
    ours = [refine_circle_centres(img, c, dark=True) for img, c, _ in views]
    rms_cv = _rms(views, [c for _, c, _ in views])
    rms_ours = _rms(views, ours)
    assert rms_ours <= 1.01 * rms_cv, f"RMS {rms_ours:.4f} px from our centres, {rms_cv:.4f} px from OpenCV's"
    assert 0.2 < rms_cv < 0.3, rms_cv  # SOURCES.md: about 0.25 px


def test_same_circles_and_most_refined(views: list) -> None:
    moved = 0
    total = 0
    for img, c, _ in views:
        ours = refine_circle_centres(img, c, dark=True)
        shift = np.hypot(*(ours - c).T)
        assert shift.max() < 0.3, f"a centre moved {shift.max():.3f} px from OpenCV's"
        moved += int((shift > 0).sum())
        total += len(c)
    assert moved >= 0.95 * total, f"only {moved} of {total} centres refined"
