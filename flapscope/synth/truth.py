"""What the synthetic rig knows exactly about a frame or a calibration pair.

Pixel positions are distorted image coordinates, (x, y), with pixel (0, 0)'s centre at
(0.0, 0.0) (formats.md). Millimetres and the rig (left camera) and hub frames of
formats.md throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Target
from flapscope.formats.images import Image

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """The marked blades' markers in one frame, M = their count, rows in ``marker_ids`` order.

    One marked blade (the paper's rig): blade 0's markers, and the scalars ``blade_azimuth_deg``,
    ``lag_deg``, ``pitch_deg`` are its own. Several: every marked blade's markers, with
    ``blade`` (M,) int64 each row's blade and ``blade_angles_deg`` (M, 3) its blade's actual
    azimuth, lag and pitch (deg); the scalars stay blade 0's.

    - ``marker_ids`` (M,) int64; ``radius_mm`` (M,) nominal layout radius; ``diameter_mm`` (M,)
    - ``centre_rig_mm``, ``centre_hub_mm`` (M, 3): the disk centres, rig and hub frames
    - ``normal_rig`` (M, 3): unit normal of the disk, facing the cameras (rig frame): the
      blade's lower surface for a rig below the rotor, its upper one for a rig above
    - ``uv_left``, ``uv_right`` (M, 2) px: projections of the true centres
    - ``centroid_left``, ``centroid_right`` (M, 2) px: area centroids of the projected disks
      (what an intensity centroid estimates); centroid - uv is the perspective (and lens) bias
    - ``visible_left``, ``visible_right`` (M,) bool: the whole disk is inside the image,
      at least 2 px from its border
    - ``flap_mm`` (M,): this frame's hub Z minus the noise-free reference model's hub Z at
      the same azimuth (per-revolution scatter and trigger jitter included)
    - ``underexposed`` (M,) bool; ``glints_left``, ``glints_right`` (G, 2) px: glint centres
    """

    label: str
    revolution: int
    azimuth_index: int
    azimuth_deg: float  # nominal: azimuth0 + i * 360 / azimuths_per_rev
    blade_azimuth_deg: float  # actual, with the trigger's jitter
    lag_deg: float
    pitch_deg: float
    marker_ids: NDArray[np.int64]
    radius_mm: F64
    diameter_mm: F64
    centre_rig_mm: F64
    centre_hub_mm: F64
    normal_rig: F64
    uv_left: F64
    uv_right: F64
    centroid_left: F64
    centroid_right: F64
    visible_left: NDArray[np.bool_]
    visible_right: NDArray[np.bool_]
    flap_mm: F64
    underexposed: NDArray[np.bool_]
    glints_left: F64
    glints_right: F64
    twist_tip_deg: float = 0.0  # blade 0's elastic twist at the tip (RotorConfig.torsion)
    blade: NDArray[np.int64] | None = None
    blade_angles_deg: F64 | None = None


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """One stereo pair, (height, width) each, uint8 (8-bit rig) or uint16, with its truth."""

    left: Image
    right: Image
    truth: FrameTruth


@dataclass(frozen=True, eq=False)
class CalibrationTruth:
    """A calibration pair's target: its pose and its N feature points' true images.

    ``rotation`` (3, 3), ``translation`` (3,) mm: X_rig = rotation X_target + translation.
    ``object_points`` (N, 3) mm target frame, OpenCV's order; ``points_rig`` (N, 3) mm.
    ``uv_left``/``uv_right`` (N, 2) px: projections of the points; ``centroid_left``/
    ``centroid_right`` (N, 2) px: for circle grids the area centroids of the projected
    disks (for a chessboard the same as uv). ``visible``: the whole board is inside
    both images.
    """

    index: int
    target: Target
    rotation: F64
    translation: F64
    object_points: F64
    points_rig: F64
    uv_left: F64
    uv_right: F64
    centroid_left: F64
    centroid_right: F64
    visible: bool
