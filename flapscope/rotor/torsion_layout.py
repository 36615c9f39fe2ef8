"""Torsion stations of a marker layout: markers of one blade at two or more chord positions.

A station is a set of markers of one blade at the same or nearby radii (within one marker
diameter of its innermost marker) and at least two chord positions (``MarkerSpec.chord_mm``,
positive towards the leading edge, 0 on the pitch axis) half a diameter or more apart.
Its section's pitch comes from the line through its markers across the chord
(:mod:`flapscope.rotor.torsion`). A layout whose markers all have chord 0 has none.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.formats import MarkerSpec


@dataclass(frozen=True)
class TorsionStation:
    """One station: ``station`` (1, 2, ... from the hub outwards on its blade), its blade, the
    radius of the section it measures (:func:`section_radius` of its markers' nominal radii,
    mm) and its markers, most forward first, with their chord positions (mm, positive towards
    the leading edge) and nominal radii."""

    station: int
    blade: int
    radius_mm: float
    marker_ids: tuple[int, ...]
    chord_mm: tuple[float, ...]
    marker_radius_mm: tuple[float, ...]

    @property
    def fore_id(self) -> int:
        return self.marker_ids[0]

    @property
    def aft_id(self) -> int:
        return self.marker_ids[-1]

    @property
    def chord_span_mm(self) -> float:
        """The layout's distance across the chord from the aft marker to the fore one."""
        return self.chord_mm[0] - self.chord_mm[-1]

    def chord_of(self) -> dict[int, float]:
        return dict(zip(self.marker_ids, self.chord_mm, strict=True))

    def to_dict(self) -> dict[str, Any]:
        return {
            "station": self.station,
            "blade": self.blade,
            "radius_mm": self.radius_mm,
            "marker_ids": list(self.marker_ids),
            "chord_mm": list(self.chord_mm),
            "marker_radius_mm": list(self.marker_radius_mm),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TorsionStation:
        return cls(
            station=int(data["station"]),
            blade=int(data["blade"]),
            radius_mm=float(data["radius_mm"]),
            marker_ids=tuple(int(i) for i in data["marker_ids"]),
            chord_mm=tuple(float(c) for c in data["chord_mm"]),
            marker_radius_mm=tuple(float(r) for r in data["marker_radius_mm"]),
        )


def torsion_stations(
    markers: Sequence[MarkerSpec], *, blade: int | None = None
) -> tuple[TorsionStation, ...]:
    """The torsion stations of a layout (only ``blade``'s if given), by blade then radius."""
    out: list[TorsionStation] = []
    blades = sorted({m.blade for m in markers if blade is None or m.blade == blade})
    for b in blades:
        specs = sorted((m for m in markers if m.blade == b), key=lambda m: (m.radius_mm, -m.chord_mm))
        groups: list[list[MarkerSpec]] = []
        for m in specs:
            g = groups[-1] if groups else None
            if g is not None and m.radius_mm - g[0].radius_mm <= max(g[0].diameter_mm, m.diameter_mm):
                g.append(m)
            else:
                groups.append([m])
        number = 0
        for g in groups:
            chords = [m.chord_mm for m in g]
            if max(chords) - min(chords) < 0.5 * min(m.diameter_mm for m in g):
                continue
            number += 1
            g = sorted(g, key=lambda m: -m.chord_mm)
            out.append(
                TorsionStation(
                    station=number,
                    blade=b,
                    radius_mm=section_radius([m.radius_mm for m in g], [m.chord_mm for m in g]),
                    marker_ids=tuple(m.id for m in g),
                    chord_mm=tuple(m.chord_mm for m in g),
                    marker_radius_mm=tuple(m.radius_mm for m in g),
                )
            )
    return tuple(out)


def section_radius(radii_mm: Sequence[float], chords_mm: Sequence[float]) -> float:
    """The radius of the section that markers at ``radii_mm`` and ``chords_mm`` measure.

    The least-squares chord line through markers at chords c_i has the direction
    sum_i w_i C(r_i), w_i = (c_i - mean c) c_i / sum_j (c_j - mean c)^2 (the w_i sum to 1),
    where C(r) is the chord direction of the section at r: so its pitch is the sections'
    pitch weighted by w_i, the pitch at sum_i w_i r_i to first order. Markers at one radius:
    that radius; one on the pitch axis and one aft of it: the aft one's.
    """
    r = np.asarray(radii_mm, dtype=np.float64)
    c = np.asarray(chords_mm, dtype=np.float64)
    dc = c - c.mean()
    w = dc * c / float(dc @ dc)
    return float(w @ r)


def has_torsion(markers: Sequence[MarkerSpec], *, blade: int | None = None) -> bool:
    """Whether the layout has a torsion station (on ``blade`` if given)."""
    return bool(torsion_stations(markers, blade=blade))
