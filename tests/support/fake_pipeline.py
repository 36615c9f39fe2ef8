"""A stand-in for flapscope.pipeline with the contract's names and shapes, for the
platform's own tests: it "measures" a frame as the mean grey level of its left image,
so the tests control results through the pixels and check the plumbing, not the science.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flapscope.formats import Calibration, CalibrationImages, Campaign, Session
from flapscope.formats.images import ImageError, decode_image
from flapscope.formats.parse import parse_calibration

FLAP_COLUMNS = (
    "azimuth_index",
    "azimuth_deg",
    "marker_id",
    "r_mm",
    "r_over_R",
    "flap_mm",
    "flap_std_mm",
    "n_used",
    "n_rejected",
)
CALLS: dict[str, int] = {"measure": 0}
# How many revolutions a reference session needs for its hub frame: a test raises it to make a
# reference fail on demand, or lowers it to "fix" the pipeline and reprocess.
REFERENCE_NEEDS: dict[str, int] = {"revolutions": 2}


class FrameError(ValueError):
    pass


class ProcessingError(ValueError):
    pass


@dataclass(frozen=True)
class FramePoints:
    revolution: int
    azimuth_index: int
    n_points: int
    level: float
    rejected: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "revolution": self.revolution,
            "azimuth_index": self.azimuth_index,
            "n_points": self.n_points,
            "level": self.level,
            "rejected": dict(self.rejected),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FramePoints:
        return cls(d["revolution"], d["azimuth_index"], d["n_points"], d["level"], d["rejected"])


@dataclass(frozen=True)
class ScenePrior:
    """The real one's shape: a dict round trip; this stand-in's frames need no windows."""

    source: str

    def to_dict(self) -> dict[str, Any]:
        return {"format": "flapscope.scene/1", "source": self.source}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenePrior:
        return cls(str(data["source"]))


@dataclass(frozen=True)
class Diagnosis:
    scene: ScenePrior | None
    findings: tuple[Any, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.scene is not None, "scene": None if self.scene is None else self.scene.to_dict()}


def probe_frames(frames: Sequence[Any], azimuths_per_rev: int, *, count: int = 8) -> list[Any]:
    return sorted(frames, key=lambda f: (f.revolution, f.azimuth_index))[:count]


def diagnose(
    campaign: Campaign, calibration: Calibration | None, reference: Session | None, frames: Sequence[Any]
) -> Diagnosis:
    """A scene "measured" from the probed frames: none if every one is black (no marker)."""
    lit = [name for name, left, _right in frames if float(np.mean(left)) > 0.0]
    return Diagnosis(ScenePrior(f"{len(lit)} frames") if lit else None)


class Measurer:
    def __init__(self, campaign: Campaign, calibration: Calibration, scene: ScenePrior | None = None) -> None:
        self.campaign = campaign
        self.size = calibration.image_size
        self.rig: Any = None  # the real Measurer's stereo rig; this stand-in measures no geometry

    def measure_bytes(
        self, left: bytes, right: bytes, *, revolution: int, azimuth_index: int, name: str = ""
    ) -> FramePoints:
        CALLS["measure"] += 1
        try:
            img = decode_image(left, name)
            decode_image(right, name)
        except ImageError as exc:
            raise FrameError(str(exc)) from exc
        level = float(np.mean(img))
        if level == 0.0:
            raise FrameError(f"{name}: no marker found (the image is black)")
        return FramePoints(revolution, azimuth_index, len(self.campaign.markers), level)


def _levels(frames: Sequence[FramePoints]) -> dict[int, list[float]]:
    out: dict[int, list[float]] = {}
    for f in frames:
        out.setdefault(f.azimuth_index, []).append(f.level)
    return out


def _revolutions(frames: Sequence[FramePoints]) -> int:
    return len({f.revolution for f in frames})


@dataclass
class ReferenceResult:
    levels: dict[int, float]
    markers: list[dict[str, Any]]
    azimuth_deg: dict[int, float]

    @property
    def hub(self) -> dict[str, Any]:
        return {"axis": [0.0, 0.0, 1.0]}

    def to_dict(self) -> dict[str, Any]:
        return {
            "levels": {str(k): v for k, v in self.levels.items()},
            "markers": self.markers,
            "azimuth_deg": {str(k): v for k, v in self.azimuth_deg.items()},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReferenceResult:
        return cls(
            {int(k): v for k, v in d["levels"].items()},
            d["markers"],
            {int(k): v for k, v in d["azimuth_deg"].items()},
        )

    def flap_rows(self) -> list[dict[str, Any]]:
        return _rows(self, {a: 0.0 for a in self.levels}, {a: 1 for a in self.levels})

    def points_rows(self) -> list[dict[str, Any]]:
        return []

    def summary(self) -> dict[str, Any]:
        return {"role": "reference", "azimuths": len(self.levels)}


def _rows(ref: ReferenceResult, flap: dict[int, float], used: dict[int, int]) -> list[dict[str, Any]]:
    rows = []
    for a in sorted(flap):
        for m in ref.markers:
            rows.append(
                {
                    "azimuth_index": a,
                    "azimuth_deg": ref.azimuth_deg[a],
                    "marker_id": m["id"],
                    "r_mm": m["radius_mm"],
                    "r_over_R": m["r_over_R"],
                    "flap_mm": flap[a] * m["radius_mm"] / 1000.0,
                    "flap_std_mm": 0.0,
                    "n_used": used[a],
                    "n_rejected": 0,
                }
            )
    return rows


def reference_result(
    campaign: Campaign, session: Session, frames: Sequence[FramePoints], *, rig: Any = None
) -> ReferenceResult:
    needs = REFERENCE_NEEDS["revolutions"]
    if _revolutions(frames) < needs:
        raise ProcessingError(
            f"{session.label}: the hub frame needs at least {needs} revolutions, got {_revolutions(frames)}"
        )
    levels = {a: float(np.mean(v)) for a, v in _levels(frames).items()}
    markers = [
        {"id": m.id, "radius_mm": m.radius_mm, "r_over_R": m.radius_mm / campaign.rotor.tip_radius_mm}
        for m in campaign.markers
    ]
    return ReferenceResult(levels, markers, {a: campaign.azimuth_deg(a) for a in levels})


@dataclass
class SessionResult:
    rows: list[dict[str, Any]]
    revolutions: int

    def to_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "revolutions": self.revolutions}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SessionResult:
        return cls(d["rows"], d["revolutions"])

    def flap_rows(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.rows]

    def modes_rows(self) -> list[dict[str, Any]]:
        azimuths = sorted({r["azimuth_index"] for r in self.rows})
        return [{"azimuth_index": a, "coefficients": [0.0, 1.0, 0.5], "rms_mm": 0.1} for a in azimuths]

    def laws_rows(self) -> list[dict[str, Any]]:
        markers = sorted({r["marker_id"] for r in self.rows})
        return [
            {
                "marker_id": m,
                "harmonic_fit": {
                    "offset_mm": 1.0,
                    "harmonics": [{"k": 1, "amplitude_mm": 2.0, "phase_deg": 10.0, "amplitude_se_mm": 0.1}],
                },
                "series": {"flap_mm": [1.0, 2.0, 3.0]},
                "spectrum": {"per_rev": [0.0, 1.0, 2.0], "amplitude_mm": [0.0, 2.0, 0.1], "n_samples": 6},
            }
            for m in markers
        ]

    def leadlag_rows(self) -> list[dict[str, Any]]:
        return [
            {"azimuth_index": a, "leadlag_deg": 0.0} for a in sorted({r["azimuth_index"] for r in self.rows})
        ]

    def points_rows(self) -> list[dict[str, Any]]:
        return [
            {
                "revolution": 0,
                "azimuth_index": r["azimuth_index"],
                "marker_id": r["marker_id"],
                "x_mm": r["r_mm"],
                "y_mm": 0.0,
                "z_mm": r["flap_mm"],
                "residual_px": 0.01,
            }
            for r in self.rows
        ]

    def summary(self) -> dict[str, Any]:
        return {"role": "measurement", "revolutions": self.revolutions}


def session_result(
    campaign: Campaign,
    session: Session,
    frames: Sequence[FramePoints],
    reference: ReferenceResult,
    *,
    rig: Any = None,
) -> SessionResult:
    if not frames:
        raise ProcessingError(f"{session.label}: no frames")
    levels = _levels(frames)
    flap = {a: float(np.mean(v)) - reference.levels.get(a, 0.0) for a, v in levels.items()}
    used = {a: len(v) for a, v in levels.items()}
    return SessionResult(_rows(reference, flap, used), _revolutions(frames))


def cyclic_results(campaign: Campaign, results: Sequence[tuple[Session, Any]]) -> list[dict[str, Any]]:
    return [
        {"label": s.label, "cyclic_deg": s.cyclic_deg, "deltas": [{"azimuth_index": 0, "delta_mm": 0.0}]}
        for s, _r in results
        if s.cyclic_deg != 0.0
    ]


SOLVED: dict[str, Any] = {}


def solve_calibration(images: CalibrationImages, bundle: Any) -> tuple[Calibration, dict[str, Any]]:
    for p in images.pairs:
        bundle.read_bytes(p.left)
        bundle.read_bytes(p.right)
    if not SOLVED:
        raise ValueError("too few usable views (0 of 1): take more calibration pictures")
    return parse_calibration(SOLVED, "calibration.json"), {
        "rms_px": SOLVED.get("rms_px"),
        "views": len(images.pairs),
    }


def process_campaign(*args: Any, **kwargs: Any) -> dict[str, Any]:
    raise NotImplementedError
