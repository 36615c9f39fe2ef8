"""Hub-frame flap sessions with known truth for the analysis tests.

Points are generated directly in the hub frame (the rig and hub-frame fit are tested
in tests/unit/rotor): marker j at radius r_j, azimuth psi, height = flap(r, psi, rev)
plus Gaussian noise of ``sigma_mm`` along Z; the reference is the flat blade at z = 0,
noise-free, so that the flap table's errors are the measurement noise alone.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from flapscope.rotor.flap import FlapResult, compute_flap, reference_heights
from flapscope.rotor.points import PointTable

FlapFn = Callable[[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]], NDArray[np.float64]]
RADII_MM: NDArray[np.float64] = 600.0 + 90.0 * np.arange(17)
TIP_MM = 2100.0
HINGE_MM = 150.0


def hub_points(
    flap: FlapFn,
    *,
    revolutions: int,
    seed: int,
    sigma_mm: float,
    radii_mm: NDArray[np.float64] = RADII_MM,
    azimuths_per_rev: int = 18,
    azimuth0_deg: float = 0.0,
) -> PointTable:
    """Hub-frame points of a ccw rotor: (revolutions * M * N) rows, noise on Z only."""
    rng = np.random.default_rng(seed)
    m, n = azimuths_per_rev, radii_mm.size
    rev = np.repeat(np.arange(revolutions), m * n)
    az = np.tile(np.repeat(np.arange(m), n), revolutions)
    r = np.tile(radii_mm, revolutions * m)
    psi = azimuth0_deg + az * 360.0 / m
    t = np.radians(psi)
    z = flap(r, psi, rev) + sigma_mm * rng.standard_normal(r.size)
    mid = np.tile(np.arange(1, n + 1), revolutions * m)
    return PointTable(rev, az, mid, np.column_stack([r * np.cos(t), r * np.sin(t), z]))


def flap_session(
    flap: FlapFn,
    *,
    revolutions: int,
    seed: int,
    sigma_mm: float,
    radii_mm: NDArray[np.float64] = RADII_MM,
    azimuths_per_rev: int = 18,
    azimuth0_deg: float = 0.0,
) -> FlapResult:
    """The flap result of a session against a flat, noise-free reference."""
    meas = hub_points(
        flap, revolutions=revolutions, seed=seed, sigma_mm=sigma_mm, radii_mm=radii_mm,
        azimuths_per_rev=azimuths_per_rev, azimuth0_deg=azimuth0_deg,
    )  # fmt: skip
    ref = hub_points(
        lambda r, p, k: np.zeros_like(r), revolutions=1, seed=0, sigma_mm=0.0, radii_mm=radii_mm,
        azimuths_per_rev=azimuths_per_rev, azimuth0_deg=azimuth0_deg,
    )  # fmt: skip
    return compute_flap(
        meas,
        reference_heights(ref),
        tip_radius_mm=TIP_MM,
        azimuths_per_rev=azimuths_per_rev,
        azimuth0_deg=azimuth0_deg,
    )
