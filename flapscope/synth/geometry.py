"""Camera and hub geometry of the synthetic rig: poses, projection and exact undistortion.

Frames: the *base* frame has its origin midway between the camera centres, x from the
left camera to the right one, z up towards the rotor (both cameras look up) and y
completing a right-handed frame; the *rig* frame is the left camera's (OpenCV axes, as
formats.md says); the *hub* frame is formats.md's. A pose (R, t) maps X_to = R X_from + t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, CameraModel
from flapscope.synth.config import RigConfig, RotorConfig

F64 = NDArray[np.float64]


def rot_x(deg: float) -> F64:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(deg: float) -> F64:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(deg: float) -> F64:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def project_points(points_cam: F64, camera: CameraModel) -> F64:
    """Distorted pixel positions (N, 2), (x, y), of points (N, 3) mm in that camera's frame.

    Uses ``cv2.projectPoints`` with the camera's K and OpenCV distortion; pixel (0, 0)'s
    centre is at (0.0, 0.0). Points must lie in front of the camera (z > 0).
    """
    pts = np.ascontiguousarray(np.asarray(points_cam, dtype=np.float64).reshape(-1, 3))
    if pts.shape[0] == 0:
        return np.zeros((0, 2))
    zero = np.zeros(3)
    uv, _ = cv2.projectPoints(pts, zero, zero, camera.K_array, camera.dist_array)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def distort_normalized(x: F64, y: F64, dist: F64) -> tuple[F64, F64]:
    """OpenCV's 5-coefficient distortion of normalised image coordinates (same shapes)."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist[:5])
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def undistort_normalized(xd: F64, yd: F64, dist: F64, *, iterations: int = 3) -> tuple[F64, F64]:
    """Normalised undistorted coordinates whose distortion is (xd, yd): Newton's method.

    Starts from the first-order radial inverse and converges quadratically: for
    |k1| <= 0.1 over the field, 2 steps leave less than 1e-14 (1e-11 px); 3 are taken.
    """
    k1, k2, p1, p2, k3 = (float(v) for v in dist[:5])
    r2d = xd * xd + yd * yd
    first = 1.0 / (1.0 + r2d * (k1 + r2d * k2))
    x = xd * first
    y = yd * first
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        d = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        fx = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
        a = radial + 2.0 * x * x * d + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * d + 2.0 * p1 * x + 2.0 * p2 * y
        c = b
        e = radial + 2.0 * y * y * d + 6.0 * p1 * y + 2.0 * p2 * x
        det = a * e - b * c
        x = x - (e * fx - b * fy) / det
        y = y - (a * fy - c * fx) / det
    return x, y


def pixel_rays(u: F64, v: F64, camera: CameraModel) -> tuple[F64, F64]:
    """Undistorted normalised ray directions (x, y; z = 1) of pixel positions (u, v)."""
    K = camera.K_array
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    yd = (v - cy) / fy
    xd = (u - cx - skew * yd) / fx
    return undistort_normalized(xd, yd, camera.dist_array)


@dataclass(frozen=True, eq=False)
class RigGeometry:
    """The true cameras and hub: intrinsics, poses and the hub-to-rig transform.

    ``base_to_left``/``base_to_right``: (R (3, 3), C (3,) mm) with X_cam = R (X_base - C).
    ``hub_to_base``: (M (3, 3), O (3,) mm) with X_base = M X_hub + O.
    """

    image_size: tuple[int, int]
    left: CameraModel
    right: CameraModel
    base_to_left: tuple[F64, F64]
    base_to_right: tuple[F64, F64]
    hub_to_base: tuple[F64, F64]

    @property
    def stereo(self) -> tuple[F64, F64]:
        """(R (3, 3), T (3,) mm) with X_right = R X_left + T (cv2.stereoCalibrate's)."""
        rl, cl = self.base_to_left
        rr, cr = self.base_to_right
        return rr @ rl.T, rr @ (cl - cr)

    @property
    def hub_to_rig(self) -> tuple[F64, F64]:
        """(R (3, 3), t (3,) mm) with X_rig = R X_hub + t."""
        rl, cl = self.base_to_left
        m, o = self.hub_to_base
        return rl @ m, rl @ (o - cl)

    def camera(self, side: str) -> CameraModel:
        return self.left if side == "left" else self.right

    def rig_to_camera(self, side: str) -> tuple[F64, F64]:
        """(R, t) with X_cam = R X_rig + t for ``side`` 'left' or 'right'."""
        if side == "left":
            return np.eye(3), np.zeros(3)
        return self.stereo

    def calibration(self) -> Calibration:
        r, t = self.stereo
        rows = tuple(tuple(float(v) for v in row) for row in r)
        return Calibration(
            image_size=self.image_size,
            left=self.left,
            right=self.right,
            R=rows,  # type: ignore[arg-type]
            T=(float(t[0]), float(t[1]), float(t[2])),
        )


def _camera_model(
    rig: RigConfig, scale: tuple[float, float], offset: tuple[float, float], dist: tuple[float, ...]
) -> CameraModel:
    f = rig.focal_px
    k = rig.width / 2048.0
    K = np.array(
        [
            [f * scale[0], 0.0, (rig.width - 1) / 2.0 + offset[0] * k],
            [0.0, f * scale[1], (rig.height - 1) / 2.0 + offset[1] * k],
            [0.0, 0.0, 1.0],
        ]
    )
    return CameraModel.from_arrays(K, np.array(dist, dtype=np.float64))


def build_geometry(rig: RigConfig, rotor: RotorConfig) -> RigGeometry:
    """The cameras and hub that ``rig`` and ``rotor`` describe."""
    toe = rig.toe_in
    half = rig.baseline_mm / 2.0
    # A camera turned by +toe about its y axis looks towards +x (its z axis tilts to +x).
    rl = rot_y(toe).T
    rr = (rot_y(-toe) @ rot_x(rig.right_pitch_deg) @ rot_z(rig.right_roll_deg)).T
    cl = np.array([-half, 0.0, 0.0])
    cr = np.array([half, 0.0, 0.0])
    tilt_axis = np.array(
        [
            math.cos(math.radians(rotor.shaft_tilt_heading_deg)),
            math.sin(math.radians(rotor.shaft_tilt_heading_deg)),
            0.0,
        ]
    )
    z_hub = cv2.Rodrigues(np.cross([0.0, 0.0, 1.0], tilt_axis) * math.radians(rotor.shaft_tilt_deg))[
        0
    ] @ np.array([0.0, 0.0, 1.0])
    heading = np.array(
        [math.cos(math.radians(rotor.x_heading_deg)), math.sin(math.radians(rotor.x_heading_deg)), 0.0]
    )
    x_hub = heading - z_hub * float(heading @ z_hub)
    x_hub /= np.linalg.norm(x_hub)
    y_hub = np.cross(z_hub, x_hub)
    m = np.column_stack([x_hub, y_hub, z_hub])
    o = np.array([rotor.hub_offset_mm[0], rotor.hub_offset_mm[1], rig.distance_mm])
    left = _camera_model(rig, rig.left_focal_scale, rig.left_principal_offset_px, rig.left_dist)
    right = _camera_model(rig, rig.right_focal_scale, rig.right_principal_offset_px, rig.right_dist)
    return RigGeometry(rig.image_size, left, right, (rl, cl), (rr, cr), (m, o))
