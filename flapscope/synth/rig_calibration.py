"""Calibration images of the synthetic rig: target poses, their truth and their images.

:class:`CalibrationRendering` is a part of :class:`flapscope.synth.rig.SyntheticRig` (which
inherits it): the calibration target posed over the field in front of both cameras, the
true image positions of its features, and its rendered images.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Target
from flapscope.formats.images import Image
from flapscope.synth.config import RigConfig
from flapscope.synth.geometry import RigGeometry, project_points, view_centre
from flapscope.synth.raster import Plane, finish, polygon_centroid, render_plane
from flapscope.synth.targets import (
    TargetPattern,
    board_extent,
    circle_radius_mm,
    object_points,
    target_outline,
)
from flapscope.synth.truth import CalibrationTruth

F64 = NDArray[np.float64]

STREAM_CAL_POSE, STREAM_CAL_NOISE = 4, 5
_OUTLINE_POINTS = 720


class CalibrationRendering:
    """Calibration poses, truth and images of a rig (mixed into SyntheticRig)."""

    rig: RigConfig
    geometry: RigGeometry

    def rng(self, stream: int, *key: int) -> np.random.Generator:  # pragma: no cover - SyntheticRig's
        raise NotImplementedError

    def sky(self) -> NDArray[np.float32]:  # pragma: no cover - SyntheticRig's
        raise NotImplementedError

    def _to_camera(self, side: str, points_rig: F64) -> F64:
        r, t = self.geometry.rig_to_camera(side)
        return np.asarray(points_rig @ r.T + t, dtype=np.float64)

    def calibration_pose(self, index: int, target_type: str | None = None) -> tuple[F64, F64]:
        """(R (3, 3), t (3,) mm), X_rig = R X_target + t, of calibration pair ``index``.

        Poses spread over a 3 x 3 grid of the field, cells 850 mm apart in a 4600 mm field
        (scaled with the rig's field across and down), +-200 mm (likewise scaled) about
        the cell centres, at ``calibration_depth`` of the distance (the paper's rig:
        4.5-5.5 m), about the point midway between the optical axes at that distance
        (:func:`view_centre`); tilted 10-40 deg (the first one square on), rolled up to 15
        deg. A draw that leaves the board partly outside either image is drawn again,
        nearer the centre.
        """
        target = self.rig.target(target_type)
        u0, v0, u1, v1 = board_extent(target)
        centre_t = np.array([(u0 + u1) / 2, (v0 + v1) / 2, 0.0])
        rl, cl = self.geometry.base_to_left
        cells = [(0, 0), (-1, -1), (1, 1), (-1, 1), (1, -1), (0, -1), (0, 1), (-1, 0), (1, 0)]
        cx, cy = cells[index % len(cells)]
        across = self.rig.field_mm / 4600.0
        down = self.rig.field_height_mm / 4600.0
        near, far = self.rig.calibration_depth
        d = self.rig.distance_mm
        centre = view_centre(self.rig, d)
        for attempt in range(200):
            rng = self.rng(STREAM_CAL_POSE, index, attempt)
            shrink = max(0.3, 1.0 - attempt / 60.0)
            pos = np.array(
                [
                    centre[0] + shrink * (cx * 850.0 * across + rng.uniform(-200.0 * across, 200.0 * across)),
                    centre[1] + shrink * (cy * 850.0 * down + rng.uniform(-200.0 * down, 200.0 * down)),
                    rng.uniform(near * d, far * d),
                ]
            )
            tilt = 0.0 if index == 0 else rng.uniform(10.0, self.rig.calibration_tilt_max_deg) * shrink
            heading = rng.uniform(0.0, 2.0 * math.pi)
            axis = np.array([math.cos(heading), math.sin(heading), 0.0]) * math.radians(tilt)
            roll = math.radians(rng.uniform(-15.0, 15.0))
            r_tb = _rodrigues(axis) @ _rodrigues(np.array([0.0, 0.0, roll]))
            origin = pos - r_tb @ centre_t
            r = rl @ r_tb
            t = rl @ (origin - cl)
            if self._outline_visible(target, r, t):
                return r, t
        raise RuntimeError(f"no pose keeps calibration target {index} inside both images")

    def _outline_visible(self, target: Target, r: F64, t: F64) -> bool:
        outline = target_outline(target) @ r.T + t
        w, h = self.rig.image_size
        for side in ("left", "right"):
            pts = self._to_camera(side, outline)
            if np.any(pts[:, 2] <= 0):
                return False
            uv = project_points(pts, self.geometry.camera(side))
            if np.any(uv < 12) or np.any(uv[:, 0] > w - 13) or np.any(uv[:, 1] > h - 13):
                return False
        return True

    def calibration_truth(self, index: int, target_type: str | None = None) -> CalibrationTruth:
        """The truth of calibration pair ``index`` (no images rendered)."""
        r, t = self.calibration_pose(index, target_type)
        return self.target_truth(self.rig.target(target_type), r, t, index=index)

    def target_truth(
        self, target: Target, rotation: F64, translation: F64, *, index: int = -1
    ) -> CalibrationTruth:
        """The truth of ``target`` posed at X_rig = rotation X_target + translation."""
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        obj = object_points(target)
        pts_rig = obj @ r.T + t
        uv: dict[str, F64] = {}
        cents: dict[str, F64] = {}
        for side in ("left", "right"):
            cam = self.geometry.camera(side)
            uv[side] = project_points(self._to_camera(side, pts_rig), cam)
            if target.type == "chessboard":
                cents[side] = uv[side].copy()
            else:
                a = np.linspace(0.0, 2.0 * math.pi, _OUTLINE_POINTS, endpoint=False)
                rad = circle_radius_mm(target)
                ring = (
                    obj[:, None, :] + rad * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)[None]
                )
                ring_rig = ring.reshape(-1, 3) @ r.T + t
                px = project_points(self._to_camera(side, ring_rig), cam).reshape(
                    len(obj), _OUTLINE_POINTS, 2
                )
                cents[side] = np.array([polygon_centroid(o)[0] for o in px])
        return CalibrationTruth(
            index,
            target,
            r,
            t,
            obj,
            pts_rig,
            uv["left"],
            uv["right"],
            cents["left"],
            cents["right"],
            self._outline_visible(target, r, t),
        )

    def render_calibration_pair(
        self, index: int, target_type: str | None = None, *, noise: bool = True, blur: bool = True
    ) -> tuple[Image, Image, CalibrationTruth]:
        """Calibration pair ``index``: left, right (height, width) uint8 (uint16 for a
        16-bit rig) and the truth."""
        truth = self.calibration_truth(index, target_type)
        left, right = self.render_target(
            truth.target,
            truth.rotation,
            truth.translation,
            rng=self.rng(STREAM_CAL_NOISE, index) if noise else None,
            blur=blur,
        )
        return left, right, truth

    def render_target(
        self,
        target: Target,
        rotation: F64,
        translation: F64,
        *,
        rng: np.random.Generator | None = None,
        blur: bool = True,
    ) -> tuple[Image, Image]:
        """Images (left, right) of ``target`` posed at X_rig = rotation X_target + translation;
        ``rng`` None renders without noise."""
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        outline = target_outline(target) @ r.T + t
        pattern = TargetPattern(target)
        images = []
        for side in ("left", "right"):
            cam = self.geometry.camera(side)
            r_c, t_c = self.geometry.rig_to_camera(side)
            img = self.sky().copy()
            uv = project_points(self._to_camera(side, outline), cam)
            h, w = img.shape
            x0, y0 = max(int(uv[:, 0].min()) - 3, 0), max(int(uv[:, 1].min()) - 3, 0)
            x1, y1 = min(int(uv[:, 0].max()) + 4, w), min(int(uv[:, 1].max()) + 4, h)
            if x1 > x0 and y1 > y0:
                plane = Plane(r_c @ t + t_c, r_c @ r[:, 0], r_c @ r[:, 1])
                img[y0:y1, x0:x1] = render_plane(
                    cam,
                    img[y0:y1, x0:x1],
                    (x0, y0),
                    plane,
                    pattern,
                    ss=self.rig.target_supersample,
                    edges=self.rig.edge_test,
                )
            images.append(finish(img, self.rig, rng, blur=blur))
        return images[0], images[1]


def _rodrigues(rvec: F64) -> F64:
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-15:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(
        np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx), dtype=np.float64
    )
