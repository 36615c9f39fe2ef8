"""Across a campaign's sessions: the tip-path plane against collective and cyclic (tpp.csv).

One row per measurement session with a blade comparison (rotor.json): its state, the
tip-path plane's cone and tilt with their U95, the largest track split, and for a session
with cyclic the change of the plane from its 0-cyclic base (the same rotor speed,
collective and approach, :func:`flapscope.analysis.cyclic.pair_cyclic_sessions`): the
cyclic deltas of the tip-path plane against the commanded cyclic, with the delta per degree
of cyclic. The deltas' U95 combine the two sessions' (independent revolutions) in quadrature.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from flapscope.analysis.cyclic import SessionDescriptor, pair_cyclic_sessions
from flapscope.analysis.track_tables import RotorResult
from flapscope.formats.tables import Column, FixedColumns, Row

TPP_FORMAT = "flapscope.tpp/1"

COLUMNS: tuple[Column, ...] = (
    Column("label", "", "the session"),
    Column("rotor_speed_rpm", "r/min", "rotor speed"),
    Column("collective_deg", "deg", "collective pitch"),
    Column("collective_approach", "", "up or down (actuator backlash), or empty"),
    Column("cyclic_deg", "deg", "commanded cyclic pitch"),
    Column("blades", "", "marked blades compared"),
    Column("cone_deg", "deg", "the tip-path plane's cone: beta0 of every blade's flap angles together"),
    Column("cone_u95_deg", "deg", "its U95"),
    Column("tilt_1c_deg", "deg", "the plane's 1/rev cosine tilt (beta1c of every blade together)"),
    Column("tilt_1c_u95_deg", "deg", "its U95"),
    Column("tilt_1s_deg", "deg", "the plane's 1/rev sine tilt"),
    Column("tilt_1s_u95_deg", "deg", "its U95"),
    Column("tilt_deg", "deg", "hypot(tilt_1c, tilt_1s): how far the plane leans"),
    Column("tilt_azimuth_deg", "deg", "atan2(tilt_1s, tilt_1c): the azimuth where the plane is highest"),
    Column("split_max_mm", "mm", "the largest blade split (rotor.json split_mm) in absolute value"),
    Column("base_label", "", "the 0-cyclic session of the same state (cyclic sessions only)"),
    Column("delta_1c_deg", "deg", "tilt_1c minus the base's: the cyclic delta of the plane"),
    Column("delta_1c_u95_deg", "deg", "its U95 (the two sessions' in quadrature)"),
    Column("delta_1s_deg", "deg", "tilt_1s minus the base's"),
    Column("delta_1s_u95_deg", "deg", "its U95"),
    Column("delta_tilt_deg", "deg", "hypot of the two deltas: how far the cyclic tilted the plane"),
    Column("delta_azimuth_deg", "deg", "atan2(delta_1s, delta_1c): towards which azimuth"),
    Column("delta_per_cyclic", "1", "delta_tilt_deg per degree of commanded cyclic"),
    Column("reason", "", "why a cyclic session has no delta (no or several bases), or empty"),
)


def _hyp(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else math.hypot(a, b)


@dataclass(frozen=True)
class TppCampaign(FixedColumns):
    """The campaign's tip-path planes, one row a session (tpp.csv; its JSON tpp.json)."""

    KIND: ClassVar[str] = "tpp"
    COLUMNS: ClassVar[tuple[Column, ...]] = COLUMNS

    sessions: tuple[Mapping[str, Any], ...]

    def rows(self) -> list[Row]:
        return [{c.name: s.get(c.name) for c in COLUMNS} for s in self.sessions]

    def to_dict(self) -> dict[str, Any]:
        return {"format": TPP_FORMAT, "sessions": [dict(s) for s in self.sessions]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TppCampaign:
        return cls(tuple(dict(s) for s in data.get("sessions", [])))


def tpp_campaign(results: Sequence[tuple[SessionDescriptor, RotorResult]]) -> TppCampaign:
    """The campaign's tip-path planes from each measurement session's state and rotor result."""
    rows: dict[str, dict[str, Any]] = {}
    for d, rotor in results:
        t = rotor.tip_path_plane
        splits = [abs(b["split_mm"]) for b in rotor.blades if b.get("split_mm") is not None]
        rows[d.label] = {
            **{c.name: None for c in COLUMNS},  # every key, null where a session has no value
            "label": d.label,
            "rotor_speed_rpm": d.rotor_speed_rpm,
            "collective_deg": d.collective_deg,
            "collective_approach": d.approach,
            "cyclic_deg": d.cyclic_deg,
            "blades": len(rotor.blades),
            **{k: t.get(k) for k in ("cone_deg", "cone_u95_deg", "tilt_1c_deg", "tilt_1c_u95_deg",
                                     "tilt_1s_deg", "tilt_1s_u95_deg", "tilt_deg", "tilt_azimuth_deg")},
            "split_max_mm": max(splits) if splits else None,
        }  # fmt: skip
    pairing = pair_cyclic_sessions([d for d, _ in results])
    for p in pairing.pairs:
        row, base = rows[p.label], rows[p.base_label]
        if None in (row["tilt_1c_deg"], row["tilt_1s_deg"], base["tilt_1c_deg"], base["tilt_1s_deg"]):
            row["reason"] = "no tilt in this session or its base"
            continue
        d1c = row["tilt_1c_deg"] - base["tilt_1c_deg"]
        d1s = row["tilt_1s_deg"] - base["tilt_1s_deg"]
        tilt = math.hypot(d1c, d1s)
        row.update(
            base_label=p.base_label,
            delta_1c_deg=d1c,
            delta_1c_u95_deg=_hyp(row["tilt_1c_u95_deg"], base["tilt_1c_u95_deg"]),
            delta_1s_deg=d1s,
            delta_1s_u95_deg=_hyp(row["tilt_1s_u95_deg"], base["tilt_1s_u95_deg"]),
            delta_tilt_deg=tilt,
            delta_azimuth_deg=math.degrees(math.atan2(d1s, d1c)),
            delta_per_cyclic=tilt / abs(p.cyclic_deg),
        )
    for label, why in pairing.unpaired:
        rows[label]["reason"] = why
    return TppCampaign(tuple(rows[d.label] for d, _ in results))


__all__ = ["TPP_FORMAT", "TppCampaign", "tpp_campaign"]
