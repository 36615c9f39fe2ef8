"""The paper's rig-to-hub rotation (its equations 4 to 8), kept only for comparison.

With the axis direction l = (A, B, C), the paper rotates about Y by
theta = arccos(B / |l|) and about X by phi = arccos(A / |l|) and applies R_y(theta) R_x(phi).
Those angles are the axis's angles to the Y and X axes, not the angles that turn it onto
Z: in general R l is not along Z (even for l = Z itself, theta = phi = 90 deg), so the
hub's XOY plane is not the rotor plane. Flapscope's own frame is
:func:`flapscope.rotor.hub.frame_from_axis`; this module exists so that the tests can
show the difference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.rotor._util import unit


def paper_angles_deg(axis: ArrayLike) -> tuple[float, float]:
    """The paper's (theta, phi) in degrees: its equations 4 and 6 for axis direction (A, B, C)."""
    a, b, _ = unit(axis)
    return float(np.degrees(np.arccos(b))), float(np.degrees(np.arccos(a)))


def paper_rotation(axis: ArrayLike) -> NDArray[np.float64]:
    """The paper's rotation R_y(theta) R_x(phi) (its equations 5, 7 and 8), (3, 3)."""
    theta, phi = np.radians(paper_angles_deg(axis))
    ry = np.array(
        [[np.cos(theta), 0.0, np.sin(theta)], [0.0, 1.0, 0.0], [-np.sin(theta), 0.0, np.cos(theta)]]
    )
    rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(phi), -np.sin(phi)], [0.0, np.sin(phi), np.cos(phi)]])
    return np.asarray(ry @ rx, dtype=np.float64)


def paper_to_hub(xyz_rig_mm: ArrayLike, axis: ArrayLike, origin_rig_mm: ArrayLike) -> NDArray[np.float64]:
    """Rig-frame (K, 3) points (mm) through the paper's transform: R_y R_x (p - o).

    Its equation 8 prints ``R_y R_z p - T`` with T = -o (equation 3); both the R_z and
    the sign of T read as misprints, so this applies the evident intent, translating
    to the origin first.
    """
    p = np.asarray(xyz_rig_mm, dtype=np.float64).reshape(-1, 3)
    r = paper_rotation(axis)
    return np.asarray((p - np.asarray(origin_rig_mm, dtype=np.float64)) @ r.T, dtype=np.float64)
