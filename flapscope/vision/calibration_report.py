"""What a calibration saw: RMS per camera, per view and per pair, views and corners dropped
and why, and (bundle adjustment) each rig parameter's standard deviation.

``to_dict()`` gives the JSON report that ``flapscope calibrate`` prints. Lengths are in the
target's unit (mm, or squares when the pitch is 1), errors in pixels; the parameter names
of ``std`` are docs/calibration.md's (``left.fx`` px, ``rvec_rad.x`` rad, ``T.x`` mm, ...).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flapscope.formats import CameraModel, Target
from flapscope.formats.models import Matrix3


class CalibrationError(ValueError):
    """A calibration refused; the message says what to do, ``report`` what was seen."""

    def __init__(self, message: str, report: CameraReport | StereoReport | None = None) -> None:
        super().__init__(message)
        self.report = report


def _round(x: float | None, digits: int = 4) -> float | None:
    return None if x is None else round(float(x), digits)


@dataclass(frozen=True)
class ViewResidual:
    """A view used in a solve: its RMS reprojection error (px) over ``points`` points."""

    name: str
    rms_px: float
    points: int

    def to_dict(self) -> dict[str, Any]:
        return {"view": self.name, "rms_px": _round(self.rms_px), "points": self.points}


@dataclass(frozen=True)
class DroppedView:
    """A view (or pair) left out of a solve, and why."""

    name: str
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"view": self.name, "reason": self.reason}


@dataclass(frozen=True)
class DroppedCorner:
    """One corner (point) of one image left out of a solve because its residual stands out.

    ``corner`` is the point's index in the detection as given (row by row of the target);
    ``residual_px`` its 2-D reprojection error when it was found out, ``sigmas`` that error
    over the robust residual scale of its camera; ``stage`` the solve that dropped it.
    """

    view: str
    camera: str
    corner: int
    residual_px: float
    sigmas: float
    stage: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "view": self.view,
            "camera": self.camera,
            "corner": self.corner,
            "residual_px": _round(self.residual_px),
            "sigmas": _round(self.sigmas, 1),
            "stage": self.stage,
        }


@dataclass(frozen=True)
class PairResidual:
    """A stereo pair used in the stereo solve: RMS (px) over both images and of each."""

    name: str
    rms_px: float
    left_rms_px: float
    right_rms_px: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "pair": self.name,
            "rms_px": _round(self.rms_px),
            "left_rms_px": _round(self.left_rms_px),
            "right_rms_px": _round(self.right_rms_px),
        }


@dataclass(frozen=True)
class CameraReport:
    """One camera's solve: overall RMS (px; None if not solved), views used and dropped."""

    camera: str
    image_size: tuple[int, int]
    rms_px: float | None
    views: tuple[ViewResidual, ...]
    dropped: tuple[DroppedView, ...]
    model: CameraModel | None
    error: str | None = None
    corners_dropped: tuple[DroppedCorner, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "status": "refused" if self.error is not None else "ok",
            "camera": self.camera,
            "image_size": list(self.image_size),
            "rms_px": _round(self.rms_px),
            "views_used": len(self.views),
            "views_dropped": len(self.dropped),
            "views": [v.to_dict() for v in self.views],
            "dropped": [d.to_dict() for d in self.dropped],
            "corners_dropped": [c.to_dict() for c in self.corners_dropped],
        }
        if self.model is not None:
            out["K"] = [list(r) for r in self.model.K]
            out["dist"] = list(self.model.dist)
        if self.error is not None:
            out["error"] = self.error
        return out


@dataclass(frozen=True)
class StereoReport:
    """A stereo solve: each camera's report, the stereo RMS (px), baseline |T| and pairs."""

    image_size: tuple[int, int]
    target: Target | None
    left: CameraReport | None
    right: CameraReport | None
    stereo_rms_px: float | None
    baseline: float | None
    pairs: tuple[PairResidual, ...]
    dropped: tuple[DroppedView, ...]
    R: Matrix3 | None = None
    T: tuple[float, float, float] | None = None
    refine_intrinsics: bool = False
    error: str | None = None
    method: str = "opencv"
    std: tuple[tuple[str, float], ...] = ()
    baseline_std: float | None = None
    sigma_px: float | None = None
    corners_dropped: tuple[DroppedCorner, ...] = ()
    single_views: tuple[ViewResidual, ...] = ()
    iterations: int | None = None

    @classmethod
    def empty(
        cls,
        image_size: tuple[int, int],
        target: Target | None,
        left: CameraReport | None,
        right: CameraReport | None,
    ) -> StereoReport:
        """A report of a solve that stopped before the stereo step."""
        return cls(image_size, target, left, right, None, None, (), ())

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "status": "refused" if self.error is not None else "ok",
            "image_size": list(self.image_size),
            "target": None if self.target is None else self.target.to_dict(),
            "left_rms_px": _round(self.left.rms_px if self.left else None),
            "right_rms_px": _round(self.right.rms_px if self.right else None),
            "stereo_rms_px": _round(self.stereo_rms_px),
            "baseline": _round(self.baseline, 6),
            "method": self.method,
            "intrinsics": "refined in the stereo solve" if self.refine_intrinsics else "fixed per camera",
            "pairs_used": len(self.pairs),
            "pairs_dropped": len(self.dropped),
            "pairs": [p.to_dict() for p in self.pairs],
            "dropped": [d.to_dict() for d in self.dropped],
            "corners_dropped": [c.to_dict() for c in self.corners_dropped],
            "left": None if self.left is None else self.left.to_dict(),
            "right": None if self.right is None else self.right.to_dict(),
        }
        if self.R is not None and self.T is not None:
            out["R"] = [list(r) for r in self.R]
            out["T"] = list(self.T)
        if self.method == "bundle":
            out["single_views"] = [v.to_dict() for v in self.single_views]
            out["sigma_px"] = _round(self.sigma_px, 5)
            out["iterations"] = self.iterations
        if self.std:
            out["std"] = {name: float(f"{value:.4g}") for name, value in self.std}
            out["baseline_std"] = None if self.baseline_std is None else float(f"{self.baseline_std:.4g}")
        if self.error is not None:
            out["error"] = self.error
        return out
