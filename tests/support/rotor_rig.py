"""Analytic rotor data for the rotor and analysis tests: known shaft axis, known flap, rig-like noise.

The rig frame is the left camera's frame (z along its optical axis, up towards the
rotor about 5 m away). The true shaft axis is tilted 1.5 deg from the rig's +z and the
hub sits 30 mm off the left camera's line to the rotor centre; 17 markers at r = 600 to
2040 mm (every 90 mm) on blade 0; 18 azimuths a revolution. Noise: each 3D point gets
0.3 mm (1 sigma) in every direction plus more along the left camera's line of sight,
for 1.0 mm in all along the depth, as stereo triangulation gives; the covariance that
goes with it is supplied.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.rotor.points import PointTable

FlapFn = Callable[[NDArray[np.float64], NDArray[np.float64], int], NDArray[np.float64]]


def reference_shape(r: NDArray[np.float64], psi_deg: NDArray[np.float64], rev: int) -> NDArray[np.float64]:
    """The flat reference blade's hub Z (mm): slight droop/cone, exactly quadratic in r, 0 at the hinge."""
    dr = r - 150.0
    return 0.002 * dr + 1.0e-6 * dr**2


@dataclass(frozen=True)
class Rig:
    """The truth of a synthetic rig: hub frame in the rig frame and the layout."""

    R_hub_from_rig: NDArray[np.float64]
    origin_rig_mm: NDArray[np.float64]
    radii_mm: NDArray[np.float64]
    marker_ids: NDArray[np.int64]
    azimuths_per_rev: int
    azimuth0_deg: float
    rotation: str
    tip_radius_mm: float = 2100.0
    hinge_offset_mm: float = 150.0

    @property
    def axis_rig(self) -> NDArray[np.float64]:
        return self.R_hub_from_rig[2]

    def psi_deg(self, azimuth_index: NDArray[np.int64]) -> NDArray[np.float64]:
        return self.azimuth0_deg + azimuth_index * 360.0 / self.azimuths_per_rev

    def session(
        self,
        *,
        revolutions: int,
        seed: int,
        flap: FlapFn = reference_shape,
        lag_deg: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
        sigma_lateral_mm: float = 0.3,
        sigma_depth_mm: float = 1.0,
        with_cov: bool = True,
    ) -> tuple[PointTable, NDArray[np.float64]]:
        """Rig-frame points of ``revolutions`` revolutions and their true hub-frame positions (K, 3)."""
        rng = np.random.default_rng(seed)
        m = self.azimuths_per_rev
        n = self.radii_mm.size
        rev = np.repeat(np.arange(revolutions), m * n)
        az = np.tile(np.repeat(np.arange(m), n), revolutions)
        mid = np.tile(self.marker_ids, revolutions * m)
        r = np.tile(self.radii_mm, revolutions * m)
        psi = self.psi_deg(az)
        sign = 1.0 if self.rotation == "ccw" else -1.0
        theta = np.radians(sign * psi + (0.0 if lag_deg is None else sign * lag_deg(psi)))
        z = np.concatenate([flap(r[rev == k], psi[rev == k], k) for k in range(revolutions)])
        hub = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
        rig = hub @ self.R_hub_from_rig + self.origin_rig_mm
        los = rig / np.linalg.norm(rig, axis=1, keepdims=True)
        extra = np.sqrt(sigma_depth_mm**2 - sigma_lateral_mm**2)
        noise = (
            sigma_lateral_mm * rng.standard_normal(rig.shape)
            + extra * rng.standard_normal((rig.shape[0], 1)) * los
        )
        cov = None
        if with_cov:
            cov = sigma_lateral_mm**2 * np.eye(3)[None, :, :] + extra**2 * los[:, :, None] * los[:, None, :]
        return PointTable(rev, az, mid, rig + noise, cov), hub


def make_rig(
    *,
    tilt_deg: float = 1.5,
    tilt_azimuth_deg: float = 40.0,
    offset_mm: tuple[float, float] = (30.0, -10.0),
    azimuths_per_rev: int = 18,
    azimuth0_deg: float = 0.0,
    rotation: str = "ccw",
    x_rig_hint: tuple[float, float, float] = (0.6, 0.8, 0.0),
) -> Rig:
    t, a = np.radians(tilt_deg), np.radians(tilt_azimuth_deg)
    z = np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)])
    h = np.asarray(x_rig_hint, dtype=np.float64)
    x = h - (h @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    # The left camera sits half a 1.2 m baseline to the left of the rig's centre line.
    origin = np.array([600.0 + offset_mm[0], offset_mm[1], 5000.0])
    radii = 600.0 + 90.0 * np.arange(17)
    return Rig(
        R_hub_from_rig=np.vstack([x, y, z]),
        origin_rig_mm=origin,
        radii_mm=radii,
        marker_ids=np.arange(1, 18, dtype=np.int64),
        azimuths_per_rev=azimuths_per_rev,
        azimuth0_deg=azimuth0_deg,
        rotation=rotation,
    )
