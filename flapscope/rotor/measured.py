"""A session's labelled 3D points as exported: hub and rig coordinates, uncertainty, residual.

The table form of the points a session's flap comes from (points.csv): one row per
observation of a marker in a frame, in the hub frame and in the rig frame (the left
camera's), with the point's standard deviation along the shaft axis from its image
centres (random) and from the calibration (systematic), and its reprojection residual.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.rotor._util import float_list, int_list
from flapscope.rotor.hub import HubFrame
from flapscope.rotor.points import PointTable


@dataclass(frozen=True)
class MeasuredPoints(FixedColumns):
    """(K,) points of a session: labels, hub and rig coordinates, sigmas, residuals.

    xyz_hub_mm, xyz_rig_mm: (K, 3) mm; sigma_z_mm: (K,) mm along the shaft axis from the
    point's covariance (0 without one); sigma_z_calib_mm: (K,) mm from the calibration's
    parameter covariance, or None when the calibration has none; residual_px: (K,)
    reprojection RMS.
    """

    KIND: ClassVar[str] = "points"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("revolution", "", "the frame's revolution"),
        Column("azimuth_index", "", "the frame's azimuth index i"),
        Column("marker_id", "", "the marker's id"),
        Column("x_mm", "mm", "hub-frame X (towards the marked blade at azimuth 0)"),
        Column("y_mm", "mm", "hub-frame Y"),
        Column("z_mm", "mm", "hub-frame Z (on the shaft axis, up)"),
        Column("x_rig_mm", "mm", "rig-frame x (the left camera's frame: right)"),
        Column("y_rig_mm", "mm", "rig-frame y (down)"),
        Column("z_rig_mm", "mm", "rig-frame z (along the left camera's optical axis)"),
        Column(
            "sigma_z_mm",
            "mm",
            "standard deviation along the shaft axis propagated from the image centres: random, it averages "
            "down over revolutions",
        ),
        Column(
            "sigma_z_calib_mm",
            "mm",
            "the same from the calibration's parameter covariance: systematic, the same in every frame; empty "
            "when the calibration has no covariance",
        ),
        Column("residual_px", "px", "reprojection RMS of the triangulated point"),
    )

    revolution: NDArray[np.int64]
    azimuth_index: NDArray[np.int64]
    marker_id: NDArray[np.int64]
    xyz_hub_mm: NDArray[np.float64]
    xyz_rig_mm: NDArray[np.float64]
    sigma_z_mm: NDArray[np.float64]
    sigma_z_calib_mm: NDArray[np.float64] | None
    residual_px: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.revolution.size)

    @classmethod
    def of(
        cls,
        points_rig: PointTable,
        hub: HubFrame,
        residual_px: NDArray[np.float64],
        sigma_z_calib_mm: NDArray[np.float64] | None = None,
    ) -> MeasuredPoints:
        """The exported points of a rig-frame point table (with its (K,) residuals) through ``hub``."""
        axis = hub.axis_rig
        sz = (
            np.sqrt(np.einsum("i,kij,j->k", axis, points_rig.cov_mm2, axis))
            if points_rig.cov_mm2 is not None
            else np.zeros(len(points_rig))
        )
        return cls(
            revolution=points_rig.revolution.copy(),
            azimuth_index=points_rig.azimuth_index.copy(),
            marker_id=points_rig.marker_id.copy(),
            xyz_hub_mm=hub.to_hub(points_rig.xyz_mm),
            xyz_rig_mm=points_rig.xyz_mm.copy(),
            sigma_z_mm=np.asarray(sz, dtype=np.float64),
            sigma_z_calib_mm=None
            if sigma_z_calib_mm is None
            else np.asarray(sigma_z_calib_mm, dtype=np.float64),
            residual_px=np.asarray(residual_px, dtype=np.float64),
        )

    def rows(self) -> list[Row]:
        """points.csv: one row per point, in the table's order."""
        hub, rig, cal = self.xyz_hub_mm, self.xyz_rig_mm, self.sigma_z_calib_mm
        return [
            {
                "revolution": int(self.revolution[k]),
                "azimuth_index": int(self.azimuth_index[k]),
                "marker_id": int(self.marker_id[k]),
                "x_mm": float(hub[k, 0]),
                "y_mm": float(hub[k, 1]),
                "z_mm": float(hub[k, 2]),
                "x_rig_mm": float(rig[k, 0]),
                "y_rig_mm": float(rig[k, 1]),
                "z_rig_mm": float(rig[k, 2]),
                "sigma_z_mm": float(self.sigma_z_mm[k]),
                "sigma_z_calib_mm": None if cal is None else float(cal[k]),
                "residual_px": float(self.residual_px[k]),
            }
            for k in range(len(self))
        ]

    def to_dict(self) -> dict[str, Any]:
        """Columns as JSON-safe lists; the coordinates as (K, 3) nested lists."""
        return {
            "revolution": int_list(self.revolution),
            "azimuth_index": int_list(self.azimuth_index),
            "marker_id": int_list(self.marker_id),
            "xyz_hub_mm": float_list(self.xyz_hub_mm.reshape(-1, 3)),
            "xyz_rig_mm": float_list(self.xyz_rig_mm.reshape(-1, 3)),
            "sigma_z_mm": float_list(self.sigma_z_mm),
            "sigma_z_calib_mm": None if self.sigma_z_calib_mm is None else float_list(self.sigma_z_calib_mm),
            "residual_px": float_list(self.residual_px),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeasuredPoints:
        """The points :meth:`to_dict` wrote."""
        cal = data.get("sigma_z_calib_mm")
        return cls(
            revolution=np.array(data["revolution"], dtype=np.int64),
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            marker_id=np.array(data["marker_id"], dtype=np.int64),
            xyz_hub_mm=np.array(data["xyz_hub_mm"], dtype=np.float64).reshape(-1, 3),
            xyz_rig_mm=np.array(data["xyz_rig_mm"], dtype=np.float64).reshape(-1, 3),
            sigma_z_mm=np.array(data["sigma_z_mm"], dtype=np.float64),
            sigma_z_calib_mm=None if cal is None else np.array(cal, dtype=np.float64),
            residual_px=np.array(data["residual_px"], dtype=np.float64),
        )
