"""Marker ids by radius from the shaft axis (a first axis: flapscope.rotor.shaft).

The markers of a blade sit at known nominal radii (``MarkerSpec.radius_mm``, the layout
drawing). A frame's 3D points, measured in the rig frame, get ids by their distance r from
the shaft axis: a common offset (the drawing against the real blade, the axis estimate)
is found by consensus, then each point takes the id whose nominal radius it matches within
a tolerance. Points that match nothing (extra), that two points claim (duplicate), or that
break the order along the blade keep no id; ids with no point are reported missing.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import MarkerSpec

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class IdAssignment:
    """ids (N,) int (-1 where not proven), radius_mm (N,), the common offset (mm), reasons, missing ids."""

    ids: NDArray[np.int64]
    radius_mm: FloatArray
    offset_mm: float
    unproven: dict[str, int]
    missing: tuple[int, ...]
    proven: NDArray[np.bool_] | None = None  # (N,) which points have an id (None: none do)

    @property
    def proven_mask(self) -> NDArray[np.bool_]:
        """(N,) bool: the points whose id is proven (their ``ids`` entry is meaningful)."""
        if self.proven is None:
            return np.zeros(self.ids.shape, dtype=bool)
        return self.proven


def radii_from_axis(points: FloatArray, axis_point: FloatArray, axis_direction: FloatArray) -> FloatArray:
    """(N,) mm: distances of (N, 3) points from the line through ``axis_point`` along ``axis_direction``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(axis_point, dtype=np.float64)
    a = np.asarray(axis_direction, dtype=np.float64)
    a = a / np.linalg.norm(a)
    return np.asarray(np.linalg.norm(p - np.outer(p @ a, a), axis=1), dtype=np.float64)


def assign_ids(
    points: FloatArray,
    axis_point: FloatArray,
    axis_direction: FloatArray,
    markers: Sequence[MarkerSpec],
    *,
    blade: int | None = None,
    tolerance_mm: float | None = None,
    max_offset_mm: float | None = None,
    chord_sign: int | None = None,
) -> IdAssignment:
    """Ids of a frame's points (N, 3) mm (ordered along the blade, either way) from their radii.

    ``markers``: the campaign's layout (only ``blade``'s if given). The offset is the shift
    of all measured radii against the nominal ones that lets most points match within
    ``tolerance_mm``, searched within +-``max_offset_mm``. Both must stay well under half
    the layout's smallest marker spacing, so that a shift by one marker cannot win: by
    default 20 and 30 mm, or a quarter and 0.35 of that spacing if it is under 80 mm.
    A layout with markers at more than one chord position (``MarkerSpec.chord_mm``) is
    matched by its 2D pattern (:mod:`flapscope.vision.ids_chord`); ``chord_sign`` says which
    way across the blade its leading edge lies (None: not known, both are tried).
    """
    specs = [m for m in markers if blade is None or m.blade == blade]
    if not specs:
        raise ValueError("no markers in the layout for this blade")
    if len({m.chord_mm for m in specs}) > 1:
        # Markers across the chord share radii: the layout's 2D pattern names them.
        from flapscope.vision.ids_chord import assign_ids_chordwise

        return assign_ids_chordwise(
            points, axis_point, axis_direction, specs, chord_sign=chord_sign,
            tolerance_mm=tolerance_mm, max_offset_mm=max_offset_mm,
        )  # fmt: skip
    # Work on ranks by nominal radius (1..K, 0 for none), so that the order check holds
    # whatever the campaign's ids are; ranks become ids (-1 for none) at the end.
    specs = sorted(specs, key=lambda m: m.radius_mm)
    nominal = np.array([m.radius_mm for m in specs], dtype=np.float64)
    id_of = np.array([m.id for m in specs], dtype=np.int64)
    spacing = float(np.diff(nominal).min()) if nominal.size > 1 else np.inf
    if tolerance_mm is None:
        tolerance_mm = min(20.0, 0.25 * spacing)
    if max_offset_mm is None:
        max_offset_mm = min(30.0, 0.35 * spacing)
    r = radii_from_axis(points, axis_point, axis_direction)
    n = r.size
    if n > 4 * len(specs) + 8:
        # The offset search is (shifts x points x markers): refuse a frame of clutter
        # rather than let it take the memory of a thousand frames.
        raise ValueError(f"{n} points for a blade of {len(specs)} markers: not a blade")
    ids = np.zeros(n, dtype=np.int64)
    reasons: Counter[str] = Counter()
    if n == 0:
        return IdAssignment(ids, r, 0.0, {}, tuple(int(i) for i in id_of))
    shifts = (r[:, None] - nominal[None, :]).ravel()
    shifts = np.concatenate([[0.0], shifts[np.abs(shifts) <= max_offset_mm]])
    resid = np.abs((r[None, :, None] - shifts[:, None, None]) - nominal[None, None, :]).min(axis=2)
    score = (resid <= tolerance_mm).sum(axis=1) - 1e-4 * np.abs(shifts)
    offset = float(shifts[int(np.argmax(score))])
    dist = np.abs((r - offset)[:, None] - nominal[None, :])
    inl = dist.min(axis=1) <= tolerance_mm
    if inl.any():
        offset += float(np.median(((r - offset) - nominal[dist.argmin(axis=1)])[inl]))
        dist = np.abs((r - offset)[:, None] - nominal[None, :])
    nearest = dist.argmin(axis=1)
    close = dist[np.arange(n), nearest] <= tolerance_mm
    reasons["extra"] += int((~close).sum())
    claimed = Counter(int(k) for k in nearest[close])
    for i in np.flatnonzero(close):
        k = int(nearest[i])
        if claimed[k] > 1:
            reasons["duplicate"] += 1
        else:
            ids[i] = k + 1
    _enforce_order(ids, reasons)
    seen = set(int(i) - 1 for i in ids if i)
    missing = tuple(int(id_of[k]) for k in range(id_of.size) if k not in seen)
    out = np.where(ids > 0, id_of[np.maximum(ids, 1) - 1], -1).astype(np.int64)
    return IdAssignment(out, r, offset, {k: v for k, v in reasons.items() if v}, missing, ids > 0)


def _enforce_order(ids: NDArray[np.int64], reasons: Counter[str]) -> None:
    """Unset ids that break a monotone run along the blade (either direction), in place."""
    idx = np.flatnonzero(ids)
    if idx.size < 3:
        return
    seq = ids[idx]
    best: list[int] = []
    for sign in (1, -1):
        keep = _longest_increasing(sign * seq)
        if len(keep) > len(best):
            best = keep
    drop = np.setdiff1d(np.arange(idx.size), np.array(best, dtype=np.intp))
    if drop.size:
        ids[idx[drop]] = 0
        reasons["order"] += int(drop.size)


def _longest_increasing(seq: NDArray[np.int64]) -> list[int]:
    """Indices of a longest strictly increasing subsequence (O(n^2), n is a blade's markers)."""
    n = seq.size
    length = np.ones(n, dtype=np.intp)
    prev = np.full(n, -1, dtype=np.intp)
    for i in range(n):
        for j in range(i):
            if seq[j] < seq[i] and length[j] + 1 > length[i]:
                length[i], prev[i] = length[j] + 1, j
    k = int(np.argmax(length))
    out: list[int] = []
    while k >= 0:
        out.append(k)
        k = int(prev[k])
    return out[::-1]
