"""The real photographs of ../shared/data (see its SOURCES.md), for the vision tests."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
CHESS = DATA / "opencv_stereo_chessboard_9x6"
CIRCLES = DATA / "opencv_circles_grid_7x7"
ACIRCLES = DATA / "opencv_acircles_grid"
CHESS_IDS = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14")
# SOURCES.md: acircles 1-3 are (7, 13), 4-6 (5, 5), 7-9 (3, 9) in OpenCV's (points per row, rows).
ACIRCLES_GRIDS = {
    1: (7, 13),
    2: (7, 13),
    3: (7, 13),
    4: (5, 5),
    5: (5, 5),
    6: (5, 5),
    7: (3, 9),
    8: (3, 9),
    9: (3, 9),
}


def gray(path: Path) -> NDArray[np.uint8]:
    """A photograph as 8-bit grayscale; fails the test, naming it, when it is missing."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert img is not None, f"{path} is missing: the real photographs are test data"
    return img  # type: ignore[no-any-return]
