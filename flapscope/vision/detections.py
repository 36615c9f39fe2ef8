"""Measured markers and their quality: what :mod:`flapscope.vision.markers` returns for a
frame and builds it from (a batch of windows, the disks :mod:`flapscope.vision.touching`
splits out of one blob).

One type for all three, defined apart from both modules, so that neither imports the other
for it; ``Detections`` stays importable from :mod:`flapscope.vision.markers`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Detections:
    """Marker centres of one image (or of part of one) and their quality; arrays of length N.

    centres (N, 2) px (x, y); axes (N, 2) px, full major and minor axes; angle_deg (N,),
    major axis from +x towards +y; contrast (N,) DN; residual (N,) px RMS of edge points
    about the fitted ellipse; sigma_px (N,) px, standard error of each coordinate of the
    centre. ``rejected`` counts refused candidates by reason (empty for a part of an image).
    """

    centres: FloatArray
    axes: FloatArray
    angle_deg: FloatArray
    contrast: FloatArray
    residual: FloatArray
    sigma_px: FloatArray
    rejected: Mapping[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.centres.shape[0])

    @classmethod
    def empty(cls, rejected: Mapping[str, int] | None = None) -> Detections:
        z2 = np.zeros((0, 2))
        z1 = np.zeros(0)
        return cls(z2, z2.copy(), z1, z1.copy(), z1.copy(), z1.copy(), dict(rejected or {}))

    @classmethod
    def concatenate(
        cls, parts: Sequence[Detections], rejected: Mapping[str, int] | None = None
    ) -> Detections:
        """The detections of ``parts`` in order, with ``rejected`` (not the parts' counts)."""
        if not parts:
            return cls.empty(rejected)
        return cls(
            np.concatenate([p.centres for p in parts], axis=0),
            np.concatenate([p.axes for p in parts], axis=0),
            np.concatenate([p.angle_deg for p in parts], axis=0),
            np.concatenate([p.contrast for p in parts], axis=0),
            np.concatenate([p.residual for p in parts], axis=0),
            np.concatenate([p.sigma_px for p in parts], axis=0),
            dict(rejected or {}),
        )

    def take(self, index: NDArray[np.intp] | NDArray[np.bool_]) -> Detections:
        """The detections at ``index`` (same rejected counts)."""
        return Detections(
            self.centres[index],
            self.axes[index],
            self.angle_deg[index],
            self.contrast[index],
            self.residual[index],
            self.sigma_px[index],
            self.rejected,
        )


__all__ = ["Detections"]
