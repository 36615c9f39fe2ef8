"""Settings of marker detection, shared by :mod:`flapscope.vision.markers` (the whole-frame
pass) and :mod:`flapscope.vision.touching` (the second look at blobs that fail as one disk).

They live apart from both so that neither imports the other for them; ``DetectOptions``
stays importable from :mod:`flapscope.vision.markers`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flapscope.vision.centres import Method


@dataclass(frozen=True)
class DetectOptions:
    """Settings of :func:`flapscope.vision.markers.detect_markers`; the defaults suit the
    paper's rig (20 px markers)."""

    stride: int = 4
    min_contrast_dn: float = 25.0  # candidate: top-hat above this, DN
    min_diameter_px: float = 12.0
    max_diameter_px: float = 32.0
    min_axis_ratio: float = 0.55  # minor / major; 0.55 allows 57 deg of tilt
    max_edge_dev_px: float = 0.15  # largest edge-point distance from the ellipse, floor
    max_edge_dev_sigmas: float = 6.0  # ... or this many edge-noise sigmas, whichever is larger
    min_snr: float = 8.0  # contrast / noise
    blur_hint_px: float = 0.7
    method: Method = "soft_moments"
    split_touching: bool = True

    @classmethod
    def for_marker_size(cls, diameter_px: float, **changes: Any) -> DetectOptions:
        """Options for markers about ``diameter_px`` across (stride, size bounds follow)."""
        stride = int(np.clip(np.floor(diameter_px / 5.0), 1, 4))
        base = cls(stride=stride, min_diameter_px=0.6 * diameter_px, max_diameter_px=2.0 * diameter_px)
        return replace(base, **changes)


__all__ = ["DetectOptions"]
