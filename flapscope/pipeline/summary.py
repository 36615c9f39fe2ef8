"""What a run did, session by session: summary.json and its table, sessions.csv.

:class:`SessionSummary` is one session's entry of summary.json (its state, the frames
used and skipped with the reason, what the frames gave, the fits' figures, warnings, or
why the session failed); :class:`RunSummary` is summary.json. Their table is one row a
session (sessions.csv): the lists of summary.json (frames skipped, rejections by reason,
warnings) become counts there.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.formats import Session
from flapscope.formats.tables import Column, FixedColumns, Row
from flapscope.pipeline.reference import ReferenceResult
from flapscope.pipeline.session import SessionResult
from flapscope.rotor.hub import HubFrame


@dataclass(frozen=True)
class SkippedFrame:
    """A frame left out of its session: which (``folder/left image``) and why."""

    frame: str
    reason: str

    def to_dict(self) -> dict[str, str]:
        return {"frame": self.frame, "reason": self.reason}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SkippedFrame:
        return cls(str(data["frame"]), str(data["reason"]))


@dataclass(frozen=True)
class FrameCounts:
    """What a session's measured frames gave: frames, frames without ids, points, revolutions, rejections."""

    frames_measured: int
    frames_without_ids: int
    points: int
    revolutions: int
    rejected: Mapping[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames_measured": self.frames_measured,
            "frames_without_ids": self.frames_without_ids,
            "points": self.points,
            "revolutions": self.revolutions,
            "rejected": dict(self.rejected),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FrameCounts:
        return cls(
            int(data["frames_measured"]),
            int(data["frames_without_ids"]),
            int(data["points"]),
            int(data["revolutions"]),
            {str(k): int(v) for k, v in data.get("rejected", {}).items()},
        )


def _range(d: Mapping[str, Any] | None) -> tuple[float, float] | None:
    return None if d is None else (float(d["min"]), float(d["max"]))


_COLUMNS: tuple[Column, ...] = (
    Column("label", "", "the session"),
    Column("role", "", "reference or measurement"),
    Column("rotor_speed_rpm", "r/min", "the session's rotor speed"),
    Column("collective_deg", "deg", "its collective pitch"),
    Column(
        "collective_approach",
        "",
        "up or down: from which side the collective was reached; empty if not given",
    ),
    Column("cyclic_deg", "deg", "its cyclic pitch"),
    Column("frames_total", "", "frames the session lists"),
    Column("frames_used", "", "frames measured (stage 1)"),
    Column(
        "frames_skipped",
        "",
        "frames left out, unreadable or refused (summary.json lists each with the reason)",
    ),
    Column("frames_without_ids", "", "measured frames with no marker matching the layout"),
    Column("points", "", "labelled 3D points"),
    Column("revolutions", "", "revolutions with points"),
    Column("mode_fit_rms_min_mm", "mm", "the smallest mode-fit RMS over the azimuths (measurement sessions)"),
    Column("mode_fit_rms_max_mm", "mm", "the largest"),
    Column("n_mode_failures", "", "azimuths without a mode fit (summary.json says why)"),
    Column("flap_min_mm", "mm", "the smallest mean flap of flap.csv (measurement sessions)"),
    Column("flap_max_mm", "mm", "the largest"),
    Column("n_missing_reference", "", "azimuth-marker pairs measured but absent from the reference"),
    Column("n_warnings", "", "warnings (summary.json gives them)"),
    Column("error", "", "why the session could not be processed; empty when it was"),
)


@dataclass(frozen=True)
class SessionSummary(FixedColumns):
    """One session's entry of summary.json; its table is its one row of sessions.csv.

    counts is None for a session that failed (``error``); hub_frame is the reference
    session's; the mode and flap figures and the warnings are a measurement session's.
    """

    KIND: ClassVar[str] = "summary"
    COLUMNS: ClassVar[tuple[Column, ...]] = _COLUMNS

    label: str
    role: str
    rotor_speed_rpm: float
    collective_deg: float
    collective_approach: str | None
    cyclic_deg: float
    frames_total: int
    frames_used: int
    frames_skipped: tuple[SkippedFrame, ...] = ()
    counts: FrameCounts | None = None
    hub_frame: HubFrame | None = None
    mode_fit_rms_mm: tuple[float, float] | None = None
    mode_failures: Mapping[int, str] = field(default_factory=dict)
    flap_mm: tuple[float, float] | None = None
    missing_reference: tuple[tuple[int, int], ...] = ()
    warnings: tuple[str, ...] = ()
    error: str | None = None

    @property
    def is_reference(self) -> bool:
        return self.hub_frame is not None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"label": self.label, "role": self.role}
        if self.error is None and self.counts is not None:
            if self.is_reference and self.hub_frame is not None:
                out["hub_frame"] = self.hub_frame.to_dict()
                out.update(self.counts.to_dict())
            else:
                r, f = self.mode_fit_rms_mm, self.flap_mm
                out["mode_fit_rms_mm"] = None if r is None else {"min": r[0], "max": r[1]}
                out["mode_failures"] = {str(k): v for k, v in self.mode_failures.items()}
                out["flap_mm"] = None if f is None else {"min": f[0], "max": f[1]}
                out.update(self.counts.to_dict())
                out["missing_reference"] = [list(k) for k in self.missing_reference]
                out["warnings"] = list(self.warnings)
        out.update(
            {
                "rotor_speed_rpm": self.rotor_speed_rpm,
                "collective_deg": self.collective_deg,
                "collective_approach": self.collective_approach,
                "cyclic_deg": self.cyclic_deg,
                "frames_total": self.frames_total,
                "frames_used": self.frames_used,
                "frames_skipped": [k.to_dict() for k in self.frames_skipped],
            }
        )
        if self.error is not None:
            out["error"] = self.error
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SessionSummary:
        hub = data.get("hub_frame")
        approach = data.get("collective_approach")
        return cls(
            label=str(data["label"]),
            role=str(data["role"]),
            rotor_speed_rpm=float(data["rotor_speed_rpm"]),
            collective_deg=float(data["collective_deg"]),
            collective_approach=None if approach is None else str(approach),
            cyclic_deg=float(data["cyclic_deg"]),
            frames_total=int(data["frames_total"]),
            frames_used=int(data["frames_used"]),
            frames_skipped=tuple(SkippedFrame.from_dict(k) for k in data.get("frames_skipped", [])),
            counts=FrameCounts.from_dict(data) if "frames_measured" in data else None,
            hub_frame=None if hub is None else HubFrame.from_dict(hub),
            mode_fit_rms_mm=_range(data.get("mode_fit_rms_mm")),
            mode_failures={int(k): str(v) for k, v in data.get("mode_failures", {}).items()},
            flap_mm=_range(data.get("flap_mm")),
            missing_reference=tuple((int(a), int(m)) for a, m in data.get("missing_reference", [])),
            warnings=tuple(str(w) for w in data.get("warnings", [])),
            error=None if data.get("error") is None else str(data["error"]),
        )

    def rows(self) -> list[Row]:
        c, r, f = self.counts, self.mode_fit_rms_mm, self.flap_mm
        return [
            {
                "label": self.label,
                "role": self.role,
                "rotor_speed_rpm": self.rotor_speed_rpm,
                "collective_deg": self.collective_deg,
                "collective_approach": self.collective_approach,
                "cyclic_deg": self.cyclic_deg,
                "frames_total": self.frames_total,
                "frames_used": self.frames_used,
                "frames_skipped": len(self.frames_skipped),
                "frames_without_ids": None if c is None else c.frames_without_ids,
                "points": None if c is None else c.points,
                "revolutions": None if c is None else c.revolutions,
                "mode_fit_rms_min_mm": None if r is None else r[0],
                "mode_fit_rms_max_mm": None if r is None else r[1],
                "n_mode_failures": len(self.mode_failures),
                "flap_min_mm": None if f is None else f[0],
                "flap_max_mm": None if f is None else f[1],
                "n_missing_reference": len(self.missing_reference),
                "n_warnings": len(self.warnings),
                "error": self.error,
            }
        ]


def session_summary(
    session: Session,
    result: SessionResult | ReferenceResult | None,
    *,
    frames_used: int,
    skipped: Sequence[SkippedFrame] = (),
    error: str | None = None,
) -> SessionSummary:
    """The summary of a session: its state, its frames, and what its result (None: ``error``) says."""
    base = SessionSummary(
        label=session.label,
        role=session.role,
        rotor_speed_rpm=session.rotor_speed_rpm,
        collective_deg=session.collective_deg,
        collective_approach=session.collective_approach,
        cyclic_deg=session.cyclic_deg,
        frames_total=len(session.frames),
        frames_used=frames_used,
        frames_skipped=tuple(skipped),
        error=error,
    )
    if result is None:
        return base
    counts = FrameCounts.from_dict(result.counts)
    if isinstance(result, ReferenceResult):
        return replace(base, counts=counts, hub_frame=result.hub)
    rms = [f.rms_mm for f in result.modes.fits]
    t = result.flap.table
    return replace(
        base,
        counts=counts,
        mode_fit_rms_mm=(min(rms), max(rms)) if rms else None,
        mode_failures=dict(result.modes.failures),
        flap_mm=(float(t.flap_mm.min()), float(t.flap_mm.max())),
        missing_reference=result.flap.missing_reference,
        warnings=tuple(str(w) for w in result.counts.get("warnings", [])),
    )


@dataclass(frozen=True)
class RunSummary(FixedColumns):
    """summary.json of `flapscope process`; its table sessions.csv, one row a session.

    calibration: whether it was solved from images, and its report (the JSON
    ``flapscope calibrate`` prints) or None; scene: scene.json's object; cyclic: the
    cyclic fits (summary.json leaves out their deltas: cyclic.json has them).
    """

    KIND: ClassVar[str] = "sessions"
    COLUMNS: ClassVar[tuple[Column, ...]] = _COLUMNS

    campaign: str
    out: str
    solved_from_images: bool
    calibration_report: Mapping[str, Any] | None
    scene: Mapping[str, Any]
    sessions: tuple[SessionSummary, ...]
    cyclic: CyclicResults
    workers: int
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "campaign": self.campaign,
            "out": self.out,
            "calibration": {
                "solved_from_images": self.solved_from_images,
                "report": None if self.calibration_report is None else dict(self.calibration_report),
            },
            "scene": dict(self.scene),
            "sessions": [s.to_dict() for s in self.sessions],
            "cyclic": [
                {k: v for k, v in c.items() if k not in ("deltas", "delta_errors")}
                for c in self.cyclic.to_dict()["cyclic"]
            ],
            "workers": self.workers,
            "wall_s": self.wall_s,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSummary:
        cal = data["calibration"]
        return cls(
            campaign=str(data["campaign"]),
            out=str(data["out"]),
            solved_from_images=bool(cal["solved_from_images"]),
            calibration_report=None if cal.get("report") is None else dict(cal["report"]),
            scene=dict(data["scene"]),
            sessions=tuple(SessionSummary.from_dict(s) for s in data["sessions"]),
            cyclic=CyclicResults.from_dict({"cyclic": data.get("cyclic", [])}),
            workers=int(data["workers"]),
            wall_s=float(data["wall_s"]),
        )

    def rows(self) -> list[Row]:
        return [row for s in self.sessions for row in s.rows()]
