"""Camera and hub geometry of the synthetic rig: poses, projection and exact undistortion.

Frames: the *base* frame has its origin midway between the camera centres, z along the
cameras' viewing direction before toe-in (towards the rotor: up for a rig below it, down
for one above), x and y the cameras' x and y axes before toe-in; the right camera sits at
``baseline_angle_deg`` from base x towards base y (0 for the paper's rig: x from the left
camera to the right one). The *rig* frame is the left camera's (OpenCV axes, as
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


def undistort_normalized(
    xd: F64, yd: F64, dist: F64, *, iterations: int = 3, max_iterations: int = 20
) -> tuple[F64, F64]:
    """Normalised undistorted coordinates whose distortion is (xd, yd): Newton's method.

    Starts from the first-order radial inverse and converges quadratically: for
    |k1| <= 0.1 over the field, 2 steps leave less than 1e-14 (1e-11 px); ``iterations``
    (3) are always taken, then more (up to ``max_iterations``) while the last step moved a
    point by more than 1e-13, as strong distortion (k1 = -0.25 at the corners) needs.
    Within a field where the distortion is monotone (zoo.py checks its rigs') the result
    is exact to rounding.
    """
    k1, k2, p1, p2, k3 = (float(v) for v in dist[:5])
    step = math.inf
    r2d = xd * xd + yd * yd
    first = 1.0 / (1.0 + r2d * (k1 + r2d * k2))
    x = xd * first
    y = yd * first
    for it in range(max_iterations):
        if it >= iterations and step <= 1e-13:
            break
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
        dx = (e * fx - b * fy) / det
        dy = (a * fy - c * fx) / det
        x = x - dx
        y = y - dy
        step = float(np.max(np.abs(dx) + np.abs(dy), initial=0.0))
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


def unit_direction(deg: float) -> tuple[float, float]:
    """(cos, sin) of an angle in degrees, exact at multiples of 90 deg (cos 90 deg = 0.0)."""
    quarter, rest = divmod(float(deg), 90.0)
    if rest == 0.0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(quarter) % 4]
    return math.cos(math.radians(deg)), math.sin(math.radians(deg))


def baseline_direction(rig: RigConfig) -> F64:
    """Unit vector (3,) of the base frame from the left camera to the right one."""
    c, s = unit_direction(rig.baseline_angle_deg)
    return np.array([c, s, 0.0])


def view_centre(rig: RigConfig, depth_mm: float) -> F64:
    """The base-frame point (3,) mm at base z ``depth_mm`` midway between where the two
    cameras' nominal optical axes (toe-in, no mounting errors) pass that depth."""
    toe_l, toe_r = rig.toe_in_pair
    along = depth_mm * (math.tan(math.radians(toe_l)) - math.tan(math.radians(toe_r))) / 2.0
    b = baseline_direction(rig)
    return np.array([along * b[0] + 0.0, along * b[1] + 0.0, float(depth_mm)])


def build_geometry(rig: RigConfig, rotor: RotorConfig) -> RigGeometry:
    """The cameras and hub that ``rig`` and ``rotor`` describe."""
    toe_l, toe_r = rig.toe_in_pair
    half = rig.baseline_mm / 2.0
    b = baseline_direction(rig)
    # q turns base x onto the baseline; q rot_y(a) q' turns a camera by a about z x baseline.
    # A camera turned by +toe about its y axis looks towards +x (its z axis tilts to +x), so
    # the left camera's +toe and the right one's -toe turn each towards the other.
    q = np.array([[b[0], -b[1], 0.0], [b[1], b[0], 0.0], [0.0, 0.0, 1.0]])
    rl = (q @ rot_y(toe_l) @ q.T).T
    rr = (q @ rot_y(-toe_r) @ q.T @ rot_x(rig.right_pitch_deg) @ rot_z(rig.right_roll_deg)).T
    # "+ 0.0" turns the -0.0 of a zero component into 0.0 (it would show in rig.json).
    cl = -half * b + 0.0
    cr = half * b + 0.0
    tilt_axis = np.array(
        [
            math.cos(math.radians(rotor.shaft_tilt_heading_deg)),
            math.sin(math.radians(rotor.shaft_tilt_heading_deg)),
            0.0,
        ]
    )
    shaft = cv2.Rodrigues(np.cross([0.0, 0.0, 1.0], tilt_axis) * math.radians(rotor.shaft_tilt_deg))[
        0
    ] @ np.array([0.0, 0.0, 1.0])
    # Hub Z is the thrust side: away from cameras below the rotor, towards cameras above it.
    z_hub = shaft if rig.viewpoint == "below" else -shaft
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


def fitted_field_mm(rig: RigConfig, rotor: RotorConfig, points_hub: F64, *, margin_px: float) -> float:
    """The ``field_mm`` (width seen at ``distance_mm``) at which every point (N, 3) mm, hub
    frame, projects inside both images at least ``margin_px`` from each border: the longest
    focal length that holds them all, through each camera's distortion and principal point.

    Only the focal length depends on ``field_mm`` (the poses do not), and a distorted
    pixel is linear in it: u = f s_x x_d + c_x; so the fit is exact, not a search.
    """
    geo = build_geometry(rig, rotor)
    rh, th = geo.hub_to_rig
    pts_rig = np.asarray(points_hub, dtype=np.float64).reshape(-1, 3) @ rh.T + th
    w, h = rig.image_size
    f_max = math.inf
    for side in ("left", "right"):
        r, t = geo.rig_to_camera(side)
        p = pts_rig @ r.T + t
        if np.any(p[:, 2] <= 0.0):
            raise ValueError(f"some points are behind the {side} camera")
        cam = geo.camera(side)
        xd, yd = distort_normalized(p[:, 0] / p[:, 2], p[:, 1] / p[:, 2], cam.dist_array)
        k = cam.K_array
        for coord, scale, centre, size in (
            (xd, k[0, 0] / rig.focal_px, k[0, 2], w),
            (yd, k[1, 1] / rig.focal_px, k[1, 2], h),
        ):
            hi = coord[coord > 0]
            lo = coord[coord < 0]
            if hi.size:
                f_max = min(f_max, float((size - 1 - margin_px - centre) / (scale * hi.max())))
            if lo.size:
                f_max = min(f_max, float((margin_px - centre) / (scale * lo.min())))
    if not math.isfinite(f_max) or f_max <= 0.0:
        raise ValueError("no focal length holds the points inside both images")
    return float(w * rig.distance_mm / f_max)
