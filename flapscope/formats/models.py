"""The typed objects of the interchange formats (../shared/spec/formats.md, version 1).

Lengths are millimetres and angles degrees. Matrices are tuples of rows so that the
objects stay immutable and hashable; ``as_array`` helpers give NumPy views for maths.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

CAMPAIGN_FORMAT = "flapscope.campaign/1"
CALIBRATION_FORMAT = "flapscope.calibration/1"
CALIBRATION_IMAGES_FORMAT = "flapscope.calibration-images/1"
SESSION_FORMAT = "flapscope.session/1"

Rotation = Literal["ccw", "cw"]
Role = Literal["reference", "measurement"]
Approach = Literal["up", "down"]
TargetType = Literal["chessboard", "circles", "acircles"]

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class Rotor:
    tip_radius_mm: float
    hinge_offset_mm: float
    blade_count: int
    rotation: Rotation

    def to_dict(self) -> dict[str, Any]:
        return {
            "tip_radius_mm": self.tip_radius_mm,
            "hinge_offset_mm": self.hinge_offset_mm,
            "blade_count": self.blade_count,
            "rotation": self.rotation,
        }


@dataclass(frozen=True)
class MarkerSpec:
    """A marker of the layout drawing: nominal radius from the shaft, on blade ``blade``.

    ``chord_mm`` (optional, docs/formats.md): the marker's chordwise offset from the pitch
    axis, positive towards the leading edge; 0 (the default) puts it on the pitch axis.
    Markers of one blade at two or more chord positions and the same or nearby radii make
    a torsion station (:mod:`flapscope.rotor.torsion`).

    ``guide`` (optional, docs/formats.md): the marker names its blade. It sits on the blade
    line like the others, at a radius where no other marked blade has a marker, so the blade
    line that shows it is that blade, whatever the azimuth trigger says.
    """

    id: int
    blade: int
    radius_mm: float
    diameter_mm: float
    chord_mm: float = 0.0
    guide: bool = False

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "blade": self.blade,
            "radius_mm": self.radius_mm,
            "diameter_mm": self.diameter_mm,
        }
        if self.chord_mm != 0.0:
            # Written only where it says something, so a one-line layout's file is as before.
            out["chord_mm"] = self.chord_mm
        if self.guide:
            out["guide"] = True
        return out


@dataclass(frozen=True)
class TrackSettings:
    """campaign.json ``track`` (optional, docs/formats.md): how blades are compared.

    station_r_over_R: the station r_s / R of track heights and flap angles (default 0.95);
    reference_blade: the blade splits are taken against (None: the blades' mean);
    tolerance_mm: the split a test engineer acts on (the dashboard's tolerance line), or None.
    """

    station_r_over_R: float = 0.95
    reference_blade: int | None = None
    tolerance_mm: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"station_r_over_R": self.station_r_over_R}
        if self.reference_blade is not None:
            out["reference_blade"] = self.reference_blade
        if self.tolerance_mm is not None:
            out["tolerance_mm"] = self.tolerance_mm
        return out


@dataclass(frozen=True)
class Campaign:
    name: str
    rotor: Rotor
    markers: tuple[MarkerSpec, ...]
    azimuths_per_rev: int
    azimuth0_deg: float
    calibration: str
    # Optional: the rig's distance to the rotor (mm, left camera to the hub), if the
    # engineer states it; campaign.json ``"rig": {"distance_mm": ...}``. Never needed:
    # without it the distance is measured from the frames (flapscope.vision.scene).
    rig_distance_mm: float | None = None
    # Optional: how the blades are compared (campaign.json ``"track": {...}``, docs/formats.md).
    track: TrackSettings | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": CAMPAIGN_FORMAT,
            "name": self.name,
            "rotor": self.rotor.to_dict(),
            "markers": [m.to_dict() for m in self.markers],
            "azimuths_per_rev": self.azimuths_per_rev,
            "azimuth0_deg": self.azimuth0_deg,
            "calibration": self.calibration,
        }
        if self.rig_distance_mm is not None:
            out["rig"] = {"distance_mm": self.rig_distance_mm}
        if self.track is not None:
            out["track"] = self.track.to_dict()
        return out

    @property
    def marked_blades(self) -> tuple[int, ...]:
        """The blades that carry markers, ascending."""
        return tuple(sorted({m.blade for m in self.markers}))

    def blade_of(self, marker_id: int) -> int:
        """The blade of marker ``marker_id``; KeyError for an id not in the layout."""
        for m in self.markers:
            if m.id == marker_id:
                return m.blade
        raise KeyError(marker_id)

    @property
    def track_settings(self) -> TrackSettings:
        """``track`` as given, or the defaults."""
        return self.track if self.track is not None else TrackSettings()

    def azimuth_deg(self, azimuth_index: int) -> float:
        """Rotor azimuth of an azimuth index, in the direction of rotation."""
        return self.azimuth0_deg + azimuth_index * 360.0 / self.azimuths_per_rev


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics K (pixels) and OpenCV distortion coefficients."""

    K: Matrix3
    dist: tuple[float, ...]

    @property
    def K_array(self) -> NDArray[np.float64]:
        return np.array(self.K, dtype=np.float64)

    @property
    def dist_array(self) -> NDArray[np.float64]:
        return np.array(self.dist, dtype=np.float64)

    @classmethod
    def from_arrays(cls, K: NDArray[np.float64], dist: NDArray[np.float64]) -> CameraModel:
        k = np.asarray(K, dtype=np.float64).reshape(3, 3)
        rows = tuple(tuple(float(v) for v in r) for r in k)
        return cls(K=rows, dist=tuple(float(v) for v in np.asarray(dist).ravel()))  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {"K": [list(r) for r in self.K], "dist": list(self.dist)}


@dataclass(frozen=True)
class ParameterCovariance:
    """The covariance of named calibration parameters (calibration.json's ``covariance``).

    ``parameters``: P names, e.g. ``left.fx`` ... ``right.k3``, ``rvec_rad.x`` ...
    ``T.z`` (docs/calibration.md lists them and their units: px for fx fy cx cy, none for
    distortion coefficients, rad for the Rodrigues vector of R, the target's unit (mm)
    for T); ``matrix``: P rows of P, in those units' products. A parameter not named was
    held fixed (no variance).
    """

    parameters: tuple[str, ...]
    matrix: tuple[tuple[float, ...], ...]

    @property
    def array(self) -> NDArray[np.float64]:
        """(P, P) float64."""
        return np.array(self.matrix, dtype=np.float64).reshape(len(self.parameters), len(self.parameters))

    def std(self) -> dict[str, float]:
        """Each parameter's standard deviation: the square root of the diagonal."""
        d = np.sqrt(np.maximum(np.diag(self.array), 0.0))
        return {n: float(v) for n, v in zip(self.parameters, d, strict=True)}

    def to_dict(self) -> dict[str, Any]:
        return {"parameters": list(self.parameters), "matrix": [list(r) for r in self.matrix]}


@dataclass(frozen=True)
class Calibration:
    """A solved stereo calibration: X_right = R X_left + T (mm).

    ``covariance`` and ``std`` (optional, docs/calibration.md): the covariance of the
    solved rig parameters and their standard deviations, by parameter name.
    """

    image_size: tuple[int, int]
    left: CameraModel
    right: CameraModel
    R: Matrix3
    T: tuple[float, float, float]
    rms_px: float | None = None
    covariance: ParameterCovariance | None = None
    std: tuple[tuple[str, float], ...] | None = None

    @property
    def parameter_std(self) -> dict[str, float]:
        """Standard deviation of each rig parameter: ``std`` if given, else from the
        covariance's diagonal; empty when the file has neither."""
        if self.std is not None:
            return dict(self.std)
        return {} if self.covariance is None else self.covariance.std()

    @property
    def R_array(self) -> NDArray[np.float64]:
        return np.array(self.R, dtype=np.float64)

    @property
    def T_array(self) -> NDArray[np.float64]:
        return np.array(self.T, dtype=np.float64)

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.T_array))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": CALIBRATION_FORMAT,
            "image_size": list(self.image_size),
            "left": self.left.to_dict(),
            "right": self.right.to_dict(),
            "R": [list(r) for r in self.R],
            "T": list(self.T),
        }
        if self.rms_px is not None:
            out["rms_px"] = self.rms_px
        if self.covariance is not None:
            out["covariance"] = self.covariance.to_dict()
        if self.std is not None:
            out["std"] = dict(self.std)
        return out


@dataclass(frozen=True)
class Target:
    type: TargetType
    columns: int
    rows: int
    pitch_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.type, "columns": self.columns, "rows": self.rows, "pitch_mm": self.pitch_mm}


@dataclass(frozen=True)
class ImagePair:
    left: str
    right: str

    def to_dict(self) -> dict[str, Any]:
        return {"left": self.left, "right": self.right}


@dataclass(frozen=True)
class CalibrationImages:
    image_size: tuple[int, int]
    target: Target
    pairs: tuple[ImagePair, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": CALIBRATION_IMAGES_FORMAT,
            "image_size": list(self.image_size),
            "target": self.target.to_dict(),
            "pairs": [p.to_dict() for p in self.pairs],
        }


@dataclass(frozen=True)
class Frame:
    revolution: int
    azimuth_index: int
    left: str
    right: str
    time_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "revolution": self.revolution,
            "azimuth_index": self.azimuth_index,
            "left": self.left,
            "right": self.right,
        }
        if self.time_s is not None:
            out["time_s"] = self.time_s
        return out


@dataclass(frozen=True)
class Session:
    """One run state of the rotor and the frames taken in it."""

    campaign: str
    label: str
    role: Role
    rotor_speed_rpm: float
    collective_deg: float
    cyclic_deg: float
    azimuths_per_rev: int
    frames: tuple[Frame, ...] = field(default=())
    collective_approach: Approach | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": SESSION_FORMAT,
            "campaign": self.campaign,
            "label": self.label,
            "role": self.role,
            "rotor_speed_rpm": self.rotor_speed_rpm,
            "collective_deg": self.collective_deg,
        }
        if self.collective_approach is not None:
            out["collective_approach"] = self.collective_approach
        out["cyclic_deg"] = self.cyclic_deg
        out["azimuths_per_rev"] = self.azimuths_per_rev
        out["frames"] = [f.to_dict() for f in self.frames]
        return out

    @property
    def revolutions(self) -> int:
        """Number of distinct revolutions that have at least one frame."""
        return len({f.revolution for f in self.frames})
