"""Stage 2 with several marked blades: which blade each blade line of a frame is, then ids.

Stage 1 gives each frame's points in groups, one group a blade line
(:mod:`flapscope.vision.blade_lines`). Blade b sits at psi + b * 360 / B in the direction of
rotation (psi the azimuth index's, blade 0's), so a group's polar angle about the shaft
axis says which blade it is, up to a whole number of blade spacings:

- with the hub frame (measurement sessions, and the reference's second pass), blade b is
  the group at theta = sign (psi + b P) (P = 360 / B, sign the rotation's) from hub X:
  the trigger's azimuth index names the blades, as it names blade 0's azimuth;
- before it (the reference's first pass), the angle of blade 0 against the trigger's psi is
  the circular mean, over every group of every frame, of (sign theta - psi) taken modulo P:
  the blades' places are known, not which one is blade 0.

The guide marker (campaign.json ``markers[].guide``, docs/formats.md) names its blade
without trusting the trigger: a group whose radii put a marker at the guide's radius is the
guide's blade, and the other groups of that frame are named by their places from it. The
session's naming is the one most guide sightings agree on, used for the frames where the
guide is not seen; without any sighting the trigger names the blades, and before the hub
frame the blade seen nearest the rig's +x direction at psi = 0 is called blade 0, with a
warning (add a guide marker). Each blade's points then get ids by radius against its own
layout (:func:`flapscope.vision.ids.assign_ids`); two groups of one blade (a line split by
missing markers) are one.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.formats import Campaign, MarkerSpec
from flapscope.rotor.hub import rotation_sign
from flapscope.vision.ids import assign_ids
from flapscope.vision.measure import FrameMeasurement

Array = np.ndarray[Any, np.dtype[np.float64]]


@dataclass(frozen=True)
class BladeNaming:
    """How a session's blade lines got their blade numbers.

    by: ``guide`` (the guide marker), ``trigger`` (the azimuth index and the hub frame's X)
    or ``convention`` (no hub frame and no guide seen: blade 0 the blade nearest the rig's
    +x at psi = 0); guide_frames: frames in which one line showed the guide; guide_disagrees:
    guide sightings whose naming differed from the session's; shift: blade spacings the
    guide moved the naming from the trigger's (0: they agree); frames_by_blade: frames in
    which each blade was seen; warning: what a person should know, or None.
    """

    by: str
    guide_frames: int
    guide_disagrees: int
    shift: int
    frames_by_blade: dict[int, int]
    warning: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "by": self.by,
            "guide_frames": self.guide_frames,
            "guide_disagrees": self.guide_disagrees,
            "shift": self.shift,
            "frames_by_blade": {str(k): v for k, v in sorted(self.frames_by_blade.items())},
            "warning": self.warning,
        }


@dataclass(frozen=True)
class _Group:
    frame: int
    points: np.ndarray[Any, np.dtype[np.intp]]  # rows of the frame's measurement
    phase_deg: float  # sign * theta - psi, deg
    size: int


def _basis(axis_dir: Array, x_hint: Array | None) -> tuple[Array, Array, Array]:
    e3 = axis_dir / np.linalg.norm(axis_dir)
    hint = np.array([1.0, 0.0, 0.0]) if x_hint is None else np.asarray(x_hint, dtype=np.float64)
    e1 = hint - (hint @ e3) * e3
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([0.0, 1.0, 0.0]) - e3[1] * e3
    e1 = e1 / np.linalg.norm(e1)
    return e1, np.cross(e3, e1), e3


def _circular_mean(
    values_deg: Sequence[float], weights: Sequence[float], period: float
) -> tuple[float, float]:
    """(mean in (-period/2, period/2], concentration 0..1) of angles taken modulo ``period``."""
    a = np.radians(np.asarray(values_deg, dtype=np.float64) * 360.0 / period)
    w = np.asarray(weights, dtype=np.float64)
    z = np.sum(w * np.exp(1j * a)) / max(float(w.sum()), 1e-300)
    return float(np.degrees(np.angle(z)) * period / 360.0), float(abs(z))


def _wrap(x: float, period: float) -> float:
    return (x + period / 2.0) % period - period / 2.0


class BladeNamer:
    """Names the blade lines of a session's frames (see the module docstring).

    ``x_axis``: the hub frame's X in the rig frame (None before the hub frame exists);
    ``axis_dir``: the shaft axis (the hub frame's Z once it exists).
    """

    def __init__(
        self,
        campaign: Campaign,
        axis_point: Array,
        axis_dir: Array,
        *,
        x_axis: Array | None,
    ) -> None:
        self.campaign = campaign
        self.point = np.asarray(axis_point, dtype=np.float64)
        self.e1, self.e2, self.e3 = _basis(np.asarray(axis_dir, dtype=np.float64), x_axis)
        self.axis_dir = self.e3
        self.hub = x_axis is not None
        self.n_blades = campaign.rotor.blade_count
        self.period = 360.0 / self.n_blades
        self.marked = campaign.marked_blades
        self.guide: MarkerSpec | None = next((m for m in campaign.markers if m.guide), None)

    def _theta(self, xyz: Array) -> float:
        d = xyz - self.point
        return math.degrees(math.atan2(float((d @ self.e2).sum()), float((d @ self.e1).sum())))

    def _groups(self, measurements: Sequence[tuple[int, FrameMeasurement]], sign: int) -> list[_Group]:
        out = []
        for k, (az, m) in enumerate(measurements):
            group = m.group if m.group is not None else np.zeros(len(m), dtype=np.int64)
            for g in np.unique(group):
                rows = np.flatnonzero(group == g)
                theta = self._theta(m.xyz_rig_mm[rows])
                out.append(_Group(k, rows, sign * theta - self.campaign.azimuth_deg(az), rows.size))
        return out

    def _sign(self, measurements: Sequence[tuple[int, FrameMeasurement]]) -> int:
        """The sense of rotation about the axis direction: the campaign's once the axis is hub Z
        (up), else the one under which the blades keep their places from frame to frame."""
        if self.hub:
            return rotation_sign(self.campaign.rotor.rotation)
        best, best_r = 1, -1.0
        for s in (1, -1):
            gs = self._groups(measurements, s)
            _, r = _circular_mean([g.phase_deg for g in gs], [g.size for g in gs], self.period)
            if r > best_r + 1e-9:
                best, best_r = s, r
        return best

    def _has_guide(self, m: FrameMeasurement, rows: np.ndarray[Any, np.dtype[np.intp]]) -> bool:
        g = self.guide
        if g is None or rows.size < 2:
            return False
        try:
            a = assign_ids(
                m.xyz_rig_mm[rows], self.point, self.axis_dir, self.campaign.markers, blade=g.blade
            )
        except ValueError:
            return False
        return bool(np.any(a.proven_mask & (a.ids == g.id)))

    def name(
        self, measurements: Sequence[tuple[int, FrameMeasurement]]
    ) -> tuple[list[dict[int, np.ndarray[Any, np.dtype[np.intp]]]], BladeNaming]:
        """Per frame, each blade's rows of its measurement; and how they were named.

        ``measurements``: (azimuth index, measurement) of each frame, in order.
        """
        sign = self._sign(measurements)
        groups = self._groups(measurements, sign)
        p, n_b = self.period, self.n_blades
        phase0 = (
            0.0 if self.hub else _circular_mean([g.phase_deg for g in groups], [g.size for g in groups], p)[0]
        )
        slot = [round(_wrap(g.phase_deg - phase0, 360.0) / p) % n_b for g in groups]
        by_frame: dict[int, list[int]] = {}
        for i, g in enumerate(groups):
            by_frame.setdefault(g.frame, []).append(i)
        guide_slot: dict[int, int] = {}
        if self.guide is not None:
            for k, idx in by_frame.items():
                seen = [i for i in idx if self._has_guide(measurements[k][1], groups[i].points)]
                if len(seen) == 1:
                    guide_slot[k] = slot[seen[0]]
        # Slot s is the place of the blade (s - shift) blade spacings after the lowest-numbered
        # marked blade, which hub X points at (formats.md): blade (s - shift + first) mod B.
        first = min(self.marked)
        gb = 0 if self.guide is None else (self.guide.blade - first) % n_b
        votes = Counter((s - gb) % n_b for s in guide_slot.values())
        if votes:
            shift, _ = votes.most_common(1)[0]
            by, warning = "guide", None
        else:
            shift = 0
            by = "trigger" if self.hub else "convention"
            warning = (
                None
                if self.hub
                else (
                    "no guide marker seen: the blades are told apart by their places only, and blade 0 is the "
                    "one nearest the rig's +x direction at azimuth 0 (add a guide marker to the layout, "
                    "campaign.json markers[].guide, to name blade 0)"
                )
            )
        disagree = sum(1 for s in guide_slot.values() if (s - gb) % n_b != shift)
        out: list[dict[int, np.ndarray[Any, np.dtype[np.intp]]]] = [{} for _ in measurements]
        seen_by_blade: Counter[int] = Counter()
        for k, idx in by_frame.items():
            offset = (guide_slot[k] - gb) % n_b if k in guide_slot else shift
            blades: dict[int, list[np.ndarray[Any, np.dtype[np.intp]]]] = {}
            for i in idx:
                blades.setdefault((slot[i] - offset + first) % n_b, []).append(groups[i].points)
            for b, parts in blades.items():
                out[k][b] = np.sort(np.concatenate(parts))
                seen_by_blade[b] += 1
        if self.hub and shift:
            warning = (
                f"the guide marker names the blades {shift} blade spacing(s) from where the azimuth trigger puts "
                "them: the trigger was not aligned as in the reference session"
            )
        naming = BladeNaming(by, len(guide_slot), disagree, int(shift), dict(seen_by_blade), warning)
        return out, naming
