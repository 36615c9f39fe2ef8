"""A stand-in for flapscope.pipeline with the contract's names and shapes, for the
platform's own tests: it "measures" a frame as the mean grey level of its left image,
so the tests control results through the pixels and check the plumbing, not the science.

Its results are flapscope's own typed classes (FlapTable, ModeSet, TimeLaws, ...) built from
JSON of the contract's shape, so that the platform stores, serves and rebuilds them as it does
the real ones; tests/unit/backend/test_result_contract.py runs the real pipeline on a tiny
rendered campaign and checks that every kind here has exactly its keys and types.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flapscope.analysis.blade_results import (
    BladeResult,
    BladeResults,
    FlapBlades,
    LawsBlades,
    LeadLagBlades,
    ModesBlades,
)
from flapscope.analysis.cyclic import SessionDescriptor
from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.analysis.laws import TimeLaws
from flapscope.analysis.modes import ModeSet
from flapscope.analysis.tpp import TppCampaign, tpp_campaign
from flapscope.analysis.track import BladeInput, RotorGeometry
from flapscope.analysis.track_tables import RotorResult, TrackHarmonics, TrackTable, rotor_result
from flapscope.formats import Calibration, CalibrationImages, Campaign, Session
from flapscope.formats.exports import FLAP_SPEC_COLUMNS
from flapscope.formats.images import ImageError, decode_image
from flapscope.formats.parse import parse_calibration
from flapscope.formats.tables import Table
from flapscope.pipeline.summary import FrameCounts, SessionSummary, SkippedFrame
from flapscope.rotor.flap import FlapSamples, FlapTable
from flapscope.rotor.hub import HubFrame
from flapscope.rotor.leadlag import LeadLagTable
from flapscope.rotor.measured import MeasuredPoints
from flapscope.rotor.torsion import SectionSamples
from flapscope.rotor.torsion_layout import torsion_stations
from flapscope.rotor.torsion_table import CommandedPitch, TorsionTable, torsion_table

CALLS: dict[str, int] = {"measure": 0}
ORDER = 4  # of the mode fits, the real pipeline's default: modes.csv has a0_mm .. a4_mm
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


# The results: the real typed classes (so the JSON is the contract's by construction), made
# from JSON of the contract's shape with the stand-in's numbers (tests/unit/backend/
# test_result_contract.py checks every kind against the real pipeline's).


def _column(rows: Sequence[dict[str, Any]], key: str) -> list[Any]:
    return [r[key] for r in rows]


def _errors(n: int, name: str = "stand-in", *, u: float = 0.1, reference: str = "stand-in") -> dict[str, Any]:
    """flapscope.uncertainty.Errors.to_dict() of n estimates: a scatter and a reference part,
    two columns each, 3 dof (the real one's shape; flapscope.uncertainty)."""
    part = {"kind": "A", "factor": [[u, 0.0] for _ in range(n)], "dof": [3.0] * n, "unknown": [False] * n}
    return {
        "n": n,
        "parts": [
            {"name": f"scatter:{name}", "source": "scatter", **part},
            {"name": f"reference:{reference}", "source": "reference", **part},
        ],
    }


def _flap_table(
    rows: Sequence[dict[str, Any]], tip_radius_mm: float, names: tuple[str, str] = ("stand-in", "stand-in")
) -> FlapTable:
    data: dict[str, Any] = {"tip_radius_mm": tip_radius_mm}
    for c in FLAP_SPEC_COLUMNS:
        data[c] = _column(rows, c)
    data["flap_se_mm"] = [0.1 for _ in rows]
    data["flap_se_prop_mm"] = [0.05 for _ in rows]
    data["hinge_offset_mm"] = 150.0
    # Each session its own scatter, the sessions of a campaign their reference's (names: both).
    data["errors"] = _errors(len(rows), names[0], reference=names[1])
    return FlapTable.from_dict(data)


def _points(rows: Sequence[dict[str, Any]]) -> MeasuredPoints:
    return MeasuredPoints.from_dict(
        {
            "revolution": [0 for _ in rows],
            "azimuth_index": _column(rows, "azimuth_index"),
            "marker_id": _column(rows, "marker_id"),
            "xyz_hub_mm": [[r["r_mm"], 0.0, r["flap_mm"]] for r in rows],
            "xyz_rig_mm": [[r["r_mm"], 0.0, 3000.0 - r["flap_mm"]] for r in rows],
            "sigma_z_mm": [0.02 for _ in rows],
            "sigma_z_calib_mm": None,
            "residual_px": [0.01 for _ in rows],
        }
    )


def _hub(
    campaign_markers: list[dict[str, Any]], azimuth_deg: dict[int, float], rotor: dict[str, Any]
) -> HubFrame:
    return HubFrame.from_dict(
        {
            "format": "flapscope.hub-frame/1",
            "R_hub_from_rig": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            "origin_rig_mm": [0.0, 0.0, 3000.0],
            "axis_rig": [0.0, 0.0, 1.0],
            "method": "stand-in",
            "residuals": [{"marker_id": m["id"], "rms_mm": 0.05} for m in campaign_markers],
            "rejected": [],
            "rotation": rotor["rotation"],
            "rotation_observed": rotor["rotation"],
            "azimuths_per_rev": len(azimuth_deg),
            "azimuth0_deg": 0.0,
            "tip_radius_mm": rotor["tip_radius_mm"],
            "hinge_offset_mm": rotor["hinge_offset_mm"],
            "azimuth_residual_deg": [{"azimuth_index": a, "residual_deg": 0.0} for a in sorted(azimuth_deg)],
            "origin_scatter_mm": 0.1,
            "axis_kmeans_rig": [0.0, 0.0, 1.0],
            "axis_kmeans_angle_deg": 0.0,
            "warnings": [],
            "up_from": "rotation",
        }
    )


def _mode_fit(a: int, deg: float, here: list[dict[str, Any]], hinge: float) -> dict[str, Any]:
    x = [r["r_over_R"] for r in here]
    h = [r["flap_mm"] for r in here]
    return {
        "azimuth_index": a,
        "azimuth_deg": deg,
        "order": ORDER,
        "coefficients": [0.0, 1.0, 0.5, 0.0, 0.0][: ORDER + 1],
        "coef_boot_std": [0.01] * (ORDER + 1),
        "n_boot": 10,
        "hinge_r_over_R": hinge,
        "rms_mm": 0.1,
        "dof": max(len(here) - ORDER, 0),
        "cond": 10.0,
        "weighted": False,
        "r_over_R": x,
        "flap_mm": h,
        "residuals_mm": [0.0 for _ in here],
        "coef_cov": [[0.01 if i == j else 0.0 for j in range(ORDER + 1)] for i in range(ORDER + 1)],
        "errors": _errors(ORDER + 1, f"mode{a}", u=0.05),
    }


def _law(marker_id: int, r_mm: float, r_over_R: float, revolutions: list[int], m: int) -> dict[str, Any]:
    n = len(revolutions) * m
    return {
        "marker_id": marker_id,
        "r_mm": r_mm,
        "r_over_R": r_over_R,
        "harmonic_fit": {
            "marker_id": marker_id,
            "offset_mm": 1.0,
            "offset_se_mm": 0.01,
            "harmonics": [
                {
                    "k": 1,
                    "a_cos_mm": 0.5,
                    "b_sin_mm": 1.5,
                    "amplitude_mm": 2.0,
                    "phase_deg": 10.0,
                    "a_cos_se_mm": 0.1,
                    "b_sin_se_mm": 0.1,
                    "amplitude_se_mm": 0.1,
                    "phase_se_deg": 1.0,
                    "a_cos_u95_mm": 0.3,
                    "b_sin_u95_mm": 0.3,
                    "amplitude_u95_mm": 0.3,
                    "phase_u95_deg": 3.0,
                    "noise_floor_mm": 0.4,
                    "significant": True,
                    "dof": 3.0,
                    "dominant": "scatter",
                }
            ],
            "rms_mm": 0.2,
            "n_samples": n,
            "n_rejected": 0,
            "dof": n - 3,
            "cond": 1.5,
            "offset_u95_mm": 0.03,
            "order": 1,
            "errors": _errors(3, f"law{marker_id}", u=0.1),
        },
        "series": {
            "flap_mm": [float(i % m) for i in range(n)],
            "revolutions": revolutions,
            "azimuths_per_rev": m,
            "azimuth0_deg": 0.0,
            "dropped_revolutions": [99],
        },
        "spectrum": {
            "per_rev": [0.0, 1.0, 2.0],
            "omega_over_pi": [0.0, 0.5, 1.0],
            "amplitude_mm": [0.0, 2.0, 0.1],
            "n_samples": n,
            "azimuths_per_rev": m,
        },
        "paper_fit": {
            "terms": [{"amplitude_mm": 2.0, "omega_rad_per_sample": 1.0, "phase_deg": 5.0, "per_rev": 1.0}],
            "mean_mm": 1.0,
            "rms_mm": 0.3,
            "n_samples": n,
            "nfev": 12,
            "initial_per_rev": [1.0],
        },
    }


@dataclass
class ReferenceResult:
    levels: dict[int, float]
    markers: list[dict[str, Any]]
    azimuth_deg: dict[int, float]
    rotor: dict[str, Any] = field(
        default_factory=lambda: {"tip_radius_mm": 2100.0, "hinge_offset_mm": 150.0, "rotation": "ccw"}
    )
    counts: dict[str, Any] = field(default_factory=dict)
    # What identifies this reference's scatter (flapscope names it by a digest of its data):
    # one per processing, kept with the stored result.
    name: str = field(default_factory=lambda: uuid.uuid4().hex)

    @property
    def hub(self) -> HubFrame:
        return _hub(self.markers, self.azimuth_deg, self.rotor)

    @property
    def flap_table(self) -> FlapTable:
        return _flap_table(
            _rows(self, {a: 0.0 for a in self.levels}, {a: 1 for a in self.levels}),
            self.rotor["tip_radius_mm"],
            (self.name, self.name),
        )

    @property
    def points(self) -> MeasuredPoints:
        return _points(self.flap_table.rows())

    @property
    def leadlag(self) -> LeadLagTable:
        return _leadlag(sorted(self.azimuth_deg.items()), [0, 1], relative=False)

    def tables(self) -> dict[str, Table]:
        flap = self.flap_table
        blades = BladeResults(
            (BladeResult(0, flap, leadlag=self.leadlag),), int(self.rotor.get("blade_count", 4)), None
        )
        return {
            "flap": flap,
            "flap_full": flap.full(),
            "points": self.points,
            "blades": blades,
            "flap_blades": FlapBlades(blades),
            "leadlag_blades": LeadLagBlades(blades),
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "levels": {str(k): v for k, v in self.levels.items()},
            "markers": self.markers,
            "azimuth_deg": {str(k): v for k, v in self.azimuth_deg.items()},
            "rotor": self.rotor,
            "counts": self.counts,
            "name": self.name,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReferenceResult:
        return cls(
            {int(k): v for k, v in d["levels"].items()},
            d["markers"],
            {int(k): v for k, v in d["azimuth_deg"].items()},
            d["rotor"],
            d["counts"],
            d["name"],
        )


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


def _counts(frames: Sequence[FramePoints]) -> dict[str, Any]:
    rejected: dict[str, int] = {}
    for f in frames:
        for k, v in f.rejected.items():
            rejected[k] = rejected.get(k, 0) + v
    return {
        "frames_measured": len(frames),
        "frames_without_ids": 0,
        "points": sum(f.n_points for f in frames),
        "revolutions": _revolutions(frames),
        "rejected": {"left:too_small": 1, **rejected},
    }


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
    rotor = {
        "tip_radius_mm": campaign.rotor.tip_radius_mm,
        "hinge_offset_mm": campaign.rotor.hinge_offset_mm,
        "rotation": campaign.rotor.rotation,
        "blade_count": campaign.rotor.blade_count,
    }
    return ReferenceResult(
        levels, markers, {a: campaign.azimuth_deg(a) for a in levels}, rotor, _counts(frames)
    )


@dataclass
class SessionResult:
    rows: list[dict[str, Any]]
    revolutions: list[int]
    azimuths_per_rev: int
    tip_radius_mm: float
    hinge_r_over_R: float
    counts: dict[str, Any] = field(default_factory=dict)
    torsion: TorsionTable | None = None  # the real pipeline's: only for a layout with torsion stations
    names: tuple[str, str] = ("stand-in", "stand-in")  # its scatter's (its label) and its reference's
    blade_count: int = 4

    @property
    def flap_table(self) -> FlapTable:
        return _flap_table(self.rows, self.tip_radius_mm, self.names)

    @property
    def samples(self) -> FlapSamples:
        """Every row's flap once a revolution, a little higher each revolution."""
        n = len(self.revolutions)
        rows = self.rows
        return FlapSamples(
            revolution=np.array([rev for rev in self.revolutions for _ in rows], dtype=np.int64),
            azimuth_index=np.array([r["azimuth_index"] for _ in range(n) for r in rows], dtype=np.int64),
            marker_id=np.array([r["marker_id"] for _ in range(n) for r in rows], dtype=np.int64),
            r_mm=np.array([r["r_mm"] for _ in range(n) for r in rows], dtype=np.float64),
            flap_mm=np.array([r["flap_mm"] + 0.01 * k for k in range(n) for r in rows], dtype=np.float64),
            used=np.ones(n * len(rows), dtype=np.bool_),
        )

    @property
    def blades(self) -> BladeResults:
        return BladeResults(
            (BladeResult(0, self.flap_table, self.modes, self.laws, self.leadlag),), self.blade_count, None
        )

    @property
    def rotor(self) -> RotorResult:
        """The real comparison of the stand-in's one blade (its modes and samples)."""
        geo = RotorGeometry(self.tip_radius_mm, self.hinge_r_over_R * self.tip_radius_mm, self.blade_count,
                            self.azimuths_per_rev)  # fmt: skip
        return rotor_result(
            [BladeInput(0, self.modes, self.samples, self.leadlag)], geo, station_r_over_R=0.95
        )

    @property
    def points(self) -> MeasuredPoints:
        return _points(self.rows)

    @property
    def modes(self) -> ModeSet:
        azimuths = sorted({r["azimuth_index"] for r in self.rows})
        fits = []
        for a in azimuths:
            here = [r for r in self.rows if r["azimuth_index"] == a]
            fits.append(_mode_fit(a, here[0]["azimuth_deg"], here, self.hinge_r_over_R))
        return ModeSet.from_dict({"fits": fits, "failures": [], "order": ORDER})

    @property
    def laws(self) -> TimeLaws:
        markers = sorted({(r["marker_id"], r["r_mm"], r["r_over_R"]) for r in self.rows})
        m = self.azimuths_per_rev
        return TimeLaws.from_dict({"laws": [_law(i, r, x, self.revolutions, m) for i, r, x in markers]})

    @property
    def leadlag(self) -> LeadLagTable:
        azimuths = sorted({(r["azimuth_index"], r["azimuth_deg"]) for r in self.rows})
        return _leadlag(azimuths, self.revolutions, relative=True)

    def tables(self) -> dict[str, Table]:
        laws = self.laws
        return {
            "flap": self.flap_table,
            "flap_full": self.flap_table.full(),
            "points": self.points,
            "modes": self.modes,
            "laws": laws,
            "spectrum": laws.spectra(),
            "paper_fit": laws.paper_fits(),
            "series": laws.series(),
            "leadlag": self.leadlag,
            **({} if self.torsion is None else {"torsion": self.torsion}),
            "blades": self.blades,
            "flap_blades": FlapBlades(self.blades),
            "modes_blades": ModesBlades(self.blades),
            "laws_blades": LawsBlades(self.blades),
            "leadlag_blades": LeadLagBlades(self.blades),
            "rotor": self.rotor,
            "track": TrackTable(self.rotor),
            "track_harmonics": TrackHarmonics(self.rotor),
        }


def _leadlag(
    azimuths: Sequence[tuple[int, float]], revolutions: Sequence[int], *, relative: bool
) -> LeadLagTable:
    return LeadLagTable.from_dict(
        {
            "azimuth_index": [a for a, _ in azimuths],
            "azimuth_deg": [d for _, d in azimuths],
            "lag_deg": [0.0 for _ in azimuths],
            "lag_std_deg": [0.0 for _ in azimuths],
            "n_used": [len(revolutions) for _ in azimuths],
            "n_rejected": [0 for _ in azimuths],
            "samples": {
                "revolution": [rev for rev in revolutions for _ in azimuths],
                "azimuth_index": [a for _ in revolutions for a, _ in azimuths],
                "lag_deg": [0.0 for _ in revolutions for _ in azimuths],
                "used": [True for _ in revolutions for _ in azimuths],
            },
            "relative_to_reference": relative,
            "errors": _errors(len(azimuths), "lag", u=0.01),
        }
    )


def tip_path_planes(results: Sequence[tuple[Session, SessionResult | RotorResult]]) -> TppCampaign:
    """The real tpp table of the stand-in's comparisons."""
    return tpp_campaign(
        [
            (SessionDescriptor.from_session(s), r if isinstance(r, RotorResult) else r.rotor)
            for s, r in results
        ]
    )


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
    return SessionResult(
        _rows(reference, flap, used),
        sorted({f.revolution for f in frames}),
        campaign.azimuths_per_rev,
        campaign.rotor.tip_radius_mm,
        campaign.rotor.hinge_offset_mm / campaign.rotor.tip_radius_mm,
        _counts(frames),
        _torsion(campaign, session, frames, reference),
        (uuid.uuid4().hex, reference.name),
        campaign.rotor.blade_count,
    )


def _sections(keys: Sequence[tuple[int, int, float]], stations: Sequence[Any]) -> SectionSamples:
    """Stand-in sections: per (revolution, azimuth index, grey level) and station, a pitch of about
    a hundredth of the level (deg) and a pitch-axis point flapped by a thousandth of it per metre."""
    rows = [(rev, az, st, level) for rev, az, level in keys for st in stations]
    n = len(rows)
    return SectionSamples(
        revolution=np.array([r[0] for r in rows], dtype=np.int64),
        azimuth_index=np.array([r[1] for r in rows], dtype=np.int64),
        station=np.array([r[2].station for r in rows], dtype=np.int64),
        # A hundredth of the level, and a wobble so that the harmonic fits have residuals.
        theta_deg=np.array([0.01 * r[3] + 0.003 * np.sin(7 * r[0] + 3 * r[1] + r[2].station) for r in rows]),
        point_mm=np.array([[r[2].radius_mm, 0.0, 1e-6 * r[3] * r[2].radius_mm] for r in rows]).reshape(n, 3),
        motion=np.tile([0.0, 1.0, 0.0], (n, 1)),
        slope_deg=np.zeros(n),
        chord_scale=np.ones(n),
        n_markers=np.full(n, 2, dtype=np.int64),
        single={st.station: 0 for st in stations},
    )


def _torsion(
    campaign: Campaign, session: Session, frames: Sequence[FramePoints], reference: ReferenceResult
) -> TorsionTable | None:
    """The real TorsionTable of stand-in sections, for a layout with torsion stations (else None)."""
    # The measured blade's (the lowest-numbered marked one), as the real pipeline's torsion.csv.
    stations = torsion_stations(campaign.markers, blade=min(m.blade for m in campaign.markers))
    if not stations:
        return None
    # The reference's last azimuth seen in one revolution only (as the tiny campaign's, a frame
    # dropped): its pitch-axis point's uncertainty there is unknown.
    last = max(reference.levels)
    ref_keys = [
        (rev, a, level + 0.5 * rev)
        for a, level in reference.levels.items()
        for rev in ((0,) if a == last else (0, 1))
    ]
    return torsion_table(
        _sections([(f.revolution, f.azimuth_index, f.level) for f in frames], stations),
        _sections(ref_keys, stations),
        stations,
        commanded=CommandedPitch(session.collective_deg, session.cyclic_deg),
        reference_commanded=CommandedPitch(0.0, 0.0),
        tip_radius_mm=campaign.rotor.tip_radius_mm,
        hinge_offset_mm=campaign.rotor.hinge_offset_mm,
        azimuths_per_rev=campaign.azimuths_per_rev,
        azimuth0_deg=campaign.azimuth0_deg,
    )


def session_summary(
    session: Session,
    result: SessionResult | ReferenceResult | None,
    *,
    frames_used: int,
    skipped: Sequence[SkippedFrame] = (),
    error: str | None = None,
) -> SessionSummary:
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
    flap = [r["flap_mm"] for r in result.rows]
    return replace(
        base,
        counts=counts,
        mode_fit_rms_mm=(0.1, 0.1),
        mode_failures={},
        flap_mm=(min(flap), max(flap)),
        missing_reference=((0, 99),),
        warnings=("a stand-in warning",),
    )


def _sine_fit(amplitude: float, n: int) -> dict[str, Any]:
    return {
        "amplitude_mm": amplitude,
        "phase_deg": 0.0,
        "offset_mm": 0.0,
        "amplitude_se_mm": 0.1,
        "phase_se_deg": 1.0,
        "offset_se_mm": 0.1,
        "rms_mm": 0.1,
        "n_points": n,
        "dof": n - 3,
        "weighted": False,
        "amplitude_u95_mm": 0.3,
        "phase_u95_deg": 3.0,
        "offset_u95_mm": 0.3,
        "noise_floor_mm": 0.4,
        "significant": amplitude > 0.4,
        "errors": _errors(3, "sine", u=0.1),
    }


def cyclic_deltas(campaign: Campaign, results: Sequence[tuple[Session, FlapTable]]) -> CyclicResults:
    """Each cyclic session against a 0-cyclic one of the same speed and collective: the deltas of
    the mean flap over markers, per azimuth; one with no such base is listed with the reason."""
    entries: list[dict[str, Any]] = []
    for s, table in results:
        if s.cyclic_deg == 0.0:
            continue
        bases = [
            (b, t)
            for b, t in results
            if b.cyclic_deg == 0.0
            and (b.rotor_speed_rpm, b.collective_deg) == (s.rotor_speed_rpm, s.collective_deg)
        ]
        if not bases:
            entries.append(
                {
                    "label": s.label,
                    "base_label": None,
                    "failure": "no 0-cyclic session",
                    "deltas": [],
                    "fit": None,
                }
            )
            continue
        base, bt = bases[0]
        mine, theirs = table.rows(), bt.rows()
        azimuths = sorted({(r["azimuth_index"], r["azimuth_deg"]) for r in mine})
        deltas = []
        for a, deg in azimuths:
            here = [r["flap_mm"] for r in mine if r["azimuth_index"] == a]
            there = [r["flap_mm"] for r in theirs if r["azimuth_index"] == a] or [0.0]
            d = float(np.mean(here) - np.mean(there))
            deltas.append(
                {
                    "azimuth_index": a,
                    "azimuth_deg": deg,
                    "delta_mm": d,
                    "delta_se_mm": 0.1,
                    "fit_mm": d,
                    "delta_u95_mm": 0.3,
                }
            )
        amplitude = max((abs(d["delta_mm"]) for d in deltas), default=0.0)
        markers = sorted({r["marker_id"] for r in mine})
        entries.append(
            {
                "label": s.label,
                "base_label": base.label,
                "cyclic_deg": s.cyclic_deg,
                "r_over_R": 0.7,
                "fit": _sine_fit(amplitude, len(deltas)),
                "deltas": deltas,
                "delta_errors": _errors(len(deltas), "delta"),
                "per_marker": [
                    {
                        "marker_id": m,
                        "fit": _sine_fit(amplitude, len(deltas)),
                        "series": {
                            "marker_id": m,
                            "r_over_R": None,
                            "azimuth_index": [d["azimuth_index"] for d in deltas],
                            "azimuth_deg": [d["azimuth_deg"] for d in deltas],
                            "delta_mm": [d["delta_mm"] for d in deltas],
                            "delta_se_mm": [d["delta_se_mm"] for d in deltas],
                            "errors": _errors(len(deltas), f"delta{m}"),
                        },
                    }
                    for m in markers
                ],
            }
        )
    return CyclicResults.from_dict({"cyclic": entries})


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
