"""Stereo rigs with a known calibration for the calibration tests: target corners projected
through a known camera pair (no images), the synthetic rig's rendered pairs, OpenCV's plain
default calibration of the same corners, and error measures against the truth."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, CameraModel, Target
from flapscope.synth.config import RigConfig
from flapscope.synth.geometry import rot_x, rot_y, rot_z
from flapscope.synth.rig import SyntheticRig
from flapscope.vision.calibration import PairView
from flapscope.vision.targets import TargetPoints, find_target, target_object_points

F64 = NDArray[np.float64]


def _rotation(rx: float, ry: float, rz: float) -> F64:
    return np.asarray(cv2.Rodrigues(np.array([rx, ry, rz]))[0], dtype=np.float64)


@dataclass(frozen=True)
class ProjectedRig:
    """A camera pair (OpenCV models) and a target that is projected through it.

    The defaults: 2048 x 2048 px, the right camera 1.2 m to the right of the left one and
    turned 11.5 deg towards it (the rig of test_calibration.py), a 13 x 9 chessboard of
    120 mm squares."""

    size: tuple[int, int] = (2048, 2048)
    K_left: tuple[float, ...] = (2200.0, 2201.0, 1030.0, 1015.0)  # fx fy cx cy
    D_left: tuple[float, ...] = (-0.08, 0.05, 0.0004, -0.0003, 0.0)
    K_right: tuple[float, ...] = (2215.0, 2214.0, 1010.0, 1028.0)
    D_right: tuple[float, ...] = (-0.07, 0.04, -0.0002, 0.0005, 0.0)
    rvec: tuple[float, float, float] = (0.01, -0.2, 0.005)
    centre_right_mm: tuple[float, float, float] = (1200.0, 10.0, -20.0)  # in the left frame
    target: Target = field(default_factory=lambda: Target("chessboard", 13, 9, 120.0))

    @staticmethod
    def _K(k: tuple[float, ...]) -> F64:
        return np.array([[k[0], 0.0, k[2]], [0.0, k[1], k[3]], [0.0, 0.0, 1.0]])

    @property
    def calibration(self) -> Calibration:
        """The true calibration."""
        R = _rotation(*self.rvec)
        T = -R @ np.array(self.centre_right_mm)
        return Calibration(
            self.size,
            CameraModel.from_arrays(self._K(self.K_left), np.array(self.D_left)),
            CameraModel.from_arrays(self._K(self.K_right), np.array(self.D_right)),
            tuple(tuple(float(v) for v in row) for row in R),  # type: ignore[arg-type]
            (float(T[0]), float(T[1]), float(T[2])),
        )

    def pairs(self, n: int, seed: int, *, noise_px: float = 0.05) -> list[PairView]:
        """n views of the target, 3 to 5 m away, tilted up to 34 deg and rolled at random,
        wholly in both images, with Gaussian noise of noise_px on each coordinate."""
        rng = np.random.default_rng(seed)
        cal = self.calibration
        obj = target_object_points(self.target)
        centre = obj.mean(axis=0)
        r_right = cv2.Rodrigues(cal.R_array)[0]
        grid = (self.target.columns, self.target.rows)
        out: list[PairView] = []
        while len(out) < n:
            z = rng.uniform(3000.0, 5000.0)
            where = np.array([600.0 + rng.uniform(-0.32, 0.32) * z, rng.uniform(-0.32, 0.32) * z, z])
            pose = _rotation(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), 0.0) @ _rotation(
                0.0, 0.0, rng.uniform(-np.pi, np.pi)
            )
            X = (pose @ (obj - centre).T).T + where
            left = cv2.projectPoints(X, np.zeros(3), np.zeros(3), cal.left.K_array, cal.left.dist_array)[0]
            right = cv2.projectPoints(X, r_right, cal.T_array, cal.right.K_array, cal.right.dist_array)[0]
            left, right = left.reshape(-1, 2), right.reshape(-1, 2)
            w, h = self.size
            if not all(
                ((p[:, 0] > 20) & (p[:, 0] < w - 20) & (p[:, 1] > 20) & (p[:, 1] < h - 20)).all()
                for p in (left, right)
            ):
                continue
            left = left + rng.normal(0.0, noise_px, left.shape)
            right = right + rng.normal(0.0, noise_px, right.shape)
            out.append(
                PairView(
                    f"pose{len(out):02d}",
                    TargetPoints(obj, left, grid, "projected"),
                    TargetPoints(obj, right, grid, "projected"),
                )
            )
        return out


STRONG_DISTORTION = (-0.25, 0.1, 0.0005, -0.0003, -0.02)


def toe_right_rig(seed: int = 0, *, image_size: tuple[int, int] = (800, 700)) -> SyntheticRig:
    """The issue's rig at half size: 1600 x 1400 px there, here ``image_size``; strong
    distortion; 950 mm baseline; the left camera looking straight up and only the right one
    toed in, by 6 deg (RigConfig turns both cameras alike, so its geometry's right camera
    is replaced)."""
    cfg = replace(
        RigConfig(),
        image_size=image_size,
        left_dist=STRONG_DISTORTION,
        right_dist=(-0.24, 0.09, -0.0004, 0.0002, -0.015),
        baseline_mm=950.0,
        toe_in_deg=0.0,
    )
    rig = SyntheticRig(cfg, seed=seed, name="toe-right")
    rr = (rot_y(-6.0) @ rot_x(cfg.right_pitch_deg) @ rot_z(cfg.right_roll_deg)).T
    rig.geometry = replace(rig.geometry, base_to_right=(rr, rig.geometry.base_to_right[1]))
    return rig


def rig_zoo(seed: int = 0) -> dict[str, SyntheticRig]:
    """Rigs of different shapes (until flapscope.synth.zoo lands):

    - ``toe-right``: :func:`toe_right_rig`;
    - ``parallel``: both optical axes parallel (toe 0), 1400 mm baseline, 640 x 640 px;
    - ``converging``: the default rig, both cameras aimed at the hub, 640 x 640 px;
    - ``rolled-wide``: a wide 900 x 600 px sensor, 1800 mm baseline, the right camera rolled
      4 deg and pitched -2.5 deg, pincushion distortion.
    """
    base = RigConfig()
    return {
        "toe-right": toe_right_rig(seed),
        "parallel": SyntheticRig(replace(base, image_size=(640, 640), toe_in_deg=0.0), seed=seed),
        "converging": SyntheticRig(replace(base, image_size=(640, 640)), seed=seed),
        "rolled-wide": SyntheticRig(
            replace(
                base,
                image_size=(900, 600),
                baseline_mm=1800.0,
                right_roll_deg=4.0,
                right_pitch_deg=-2.5,
                left_dist=(0.06, -0.02, 0.0, 0.0, 0.0),
                right_dist=(0.05, -0.01, 0.0003, 0.0, 0.0),
            ),
            seed=seed,
        ),
    }


def rendered_pairs(rig: SyntheticRig, n: int) -> list[PairView]:
    """The rig's first n calibration pairs, rendered (noise and blur) and detected."""
    out = []
    for i in range(n):
        left, right, truth = rig.render_calibration_pair(i)
        found = [find_target(img, truth.target) for img in (left, right)]
        assert all(isinstance(f, TargetPoints) for f in found), (rig.name, i, found)
        out.append(PairView(f"pair{i:02d}", found[0], found[1]))
    return out


def opencv_default(pairs: list[PairView], size: tuple[int, int]) -> Calibration:
    """OpenCV's plain default on the same corners: cv2.calibrateCamera per camera (default
    flags and criteria), then cv2.stereoCalibrate with CALIB_USE_INTRINSIC_GUESS."""
    obj, img = [], {"left": [], "right": []}  # type: ignore[var-annotated]
    for p in pairs:
        assert isinstance(p.left, TargetPoints) and isinstance(p.right, TargetPoints)
        obj.append(np.float32(p.left.object_points))
        img["left"].append(np.float32(p.left.image_points))
        img["right"].append(np.float32(p.right.image_points))
    cams = [cv2.calibrateCamera(obj, img[s], size, None, None)[1:3] for s in ("left", "right")]
    out = cv2.stereoCalibrate(
        obj, img["left"], img["right"], *cams[0], *cams[1], size, flags=cv2.CALIB_USE_INTRINSIC_GUESS
    )
    R = np.asarray(out[5], dtype=np.float64)
    T = np.asarray(out[6], dtype=np.float64).ravel()
    return Calibration(
        size,
        CameraModel.from_arrays(out[1], out[2]),
        CameraModel.from_arrays(out[3], out[4]),
        tuple(tuple(float(v) for v in row) for row in R),  # type: ignore[arg-type]
        (float(T[0]), float(T[1]), float(T[2])),
    )


@dataclass(frozen=True)
class RigErrors:
    """Errors of a calibration against the truth: the worst focal length (fx or fy, either
    camera) and principal point (2-D, either camera) px, R deg, T mm."""

    focal_px: float
    principal_px: float
    rotation_deg: float
    translation_mm: float

    def __str__(self) -> str:
        return (
            f"f {self.focal_px:.3f} px, c {self.principal_px:.3f} px, "
            f"R {self.rotation_deg:.4f} deg, T {self.translation_mm:.3f} mm"
        )


def rig_errors(found: Calibration, truth: Calibration) -> RigErrors:
    cams = ((found.left, truth.left), (found.right, truth.right))
    focal = max(abs(a.K[i][i] - b.K[i][i]) for a, b in cams for i in (0, 1))
    principal = max(float(np.hypot(a.K[0][2] - b.K[0][2], a.K[1][2] - b.K[1][2])) for a, b in cams)
    rotation = float(np.degrees(np.linalg.norm(cv2.Rodrigues(found.R_array @ truth.R_array.T)[0])))
    translation = float(np.linalg.norm(found.T_array - truth.T_array))
    return RigErrors(focal, principal, rotation, translation)
