"""Marker ids of a layout with markers at two or more chord positions: by the layout's 2D pattern.

With one line of markers a point's radius from the shaft axis names it
(:func:`flapscope.vision.ids.assign_ids`); with markers across the chord (``MarkerSpec.chord_mm``)
two markers share a radius, so each point is placed in the rotor plane: its radius r along the
blade line and its offset y across it, y = (p . (a x u)) for the axis direction a and the blade
line's direction u (positive towards the leading edge when a points up and the rotor turns ccw
seen from above, the other way otherwise). The layout's (radius, chord) pattern is matched to
the points' (r, y) with a common shift along the blade (the drawing against the real blade, the
axis estimate) and across it (the lag, the line's estimate), and, when which way the chord runs
is not known (a first axis whose sign is arbitrary), both ways: the one that matches more points
wins, and a tie (a layout symmetric across the chord) proves nothing. The blade line is the
line through the points that the layout puts on one chord position, refitted once the first
match names them. Points matching nothing (extra) or claimed twice (duplicate) keep no id, and
on each line of the layout (one chord position) the ids must run in order along the blade.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import MarkerSpec
from flapscope.vision.ids import IdAssignment, _longest_increasing

FloatArray = NDArray[np.float64]


def is_chordwise(markers: Sequence[MarkerSpec]) -> bool:
    """Whether the markers lie at more than one chord position."""
    return len({m.chord_mm for m in markers}) > 1


def _plane_basis(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    h = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, h)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _line_direction(q: FloatArray) -> FloatArray:
    """Unit (2,) direction of the TLS line through (n, 2) points, pointing away from the origin."""
    c = q - q.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    u = vt[0]
    if float(u @ q.mean(axis=0)) < 0.0:
        u = -u
    return np.asarray(u, dtype=np.float64)


def _match(
    r: FloatArray,
    y: FloatArray,
    nom_r: FloatArray,
    nom_c: FloatArray,
    sign: float,
    tolerance_mm: float,
    max_offset_mm: float,
) -> tuple[float, NDArray[np.intp], FloatArray, tuple[float, float]]:
    """(score, nearest layout index per point, distance per point, (dr, dy)) of the best common
    shift of the points (r, y) onto the layout (nom_r, sign * nom_c)."""
    lc = sign * nom_c
    dr = (r[:, None] - nom_r[None, :]).ravel()
    dy = (y[:, None] - lc[None, :]).ravel()
    keep = (np.abs(dr) <= max_offset_mm) & (np.abs(dy) <= max_offset_mm)
    shifts = np.concatenate([[[0.0, 0.0]], np.column_stack([dr[keep], dy[keep]])])
    if shifts.shape[0] > 400:  # the same shift many times over: keep distinct ones
        shifts = np.unique(np.round(shifts / (0.25 * tolerance_mm)) * (0.25 * tolerance_mm), axis=0)
    pr = r[None, :, None] - shifts[:, 0, None, None] - nom_r[None, None, :]
    py = y[None, :, None] - shifts[:, 1, None, None] - lc[None, None, :]
    d = np.hypot(pr, py).min(axis=2)
    score = (d <= tolerance_mm).sum(axis=1) - 1e-4 * np.hypot(shifts[:, 0], shifts[:, 1])
    best = int(np.argmax(score))
    sx, sy = float(shifts[best, 0]), float(shifts[best, 1])
    dist = np.hypot((r - sx)[:, None] - nom_r[None, :], (y - sy)[:, None] - lc[None, :])
    inl = dist.min(axis=1) <= tolerance_mm
    if inl.any():  # the shift as the median of the matched points', not one pair's
        j = dist.argmin(axis=1)
        sx += float(np.median((r - sx - nom_r[j])[inl]))
        sy += float(np.median((y - sy - lc[j])[inl]))
        dist = np.hypot((r - sx)[:, None] - nom_r[None, :], (y - sy)[:, None] - lc[None, :])
    nearest = dist.argmin(axis=1)
    near = dist[np.arange(r.size), nearest]
    return float((near <= tolerance_mm).sum()), nearest.astype(np.intp), near, (sx, sy)


def assign_ids_chordwise(
    points: FloatArray,
    axis_point: FloatArray,
    axis_direction: FloatArray,
    specs: Sequence[MarkerSpec],
    *,
    chord_sign: int | None = None,
    tolerance_mm: float | None = None,
    max_offset_mm: float | None = None,
) -> IdAssignment:
    """Ids of a frame's points (N, 3) mm (rig frame) from the 2D layout of ``specs`` (one blade's).

    ``chord_sign``: +1 when y (the module docstring) is positive towards the leading edge, -1
    when negative, None when not known (both are tried). Tolerances as
    :func:`flapscope.vision.ids.assign_ids`'s, from the layout's smallest distance between two
    markers in (radius, chord): min(20 mm, a quarter of it) and min(30 mm, 0.35 of it).
    """
    specs = sorted(specs, key=lambda m: (m.chord_mm, m.radius_mm))
    nom_r = np.array([m.radius_mm for m in specs], dtype=np.float64)
    nom_c = np.array([m.chord_mm for m in specs], dtype=np.float64)
    id_of = np.array([m.id for m in specs], dtype=np.int64)
    gaps = np.hypot(nom_r[:, None] - nom_r[None, :], nom_c[:, None] - nom_c[None, :])
    np.fill_diagonal(gaps, np.inf)
    spacing = float(gaps.min()) if nom_r.size > 1 else np.inf
    tol = min(20.0, 0.25 * spacing) if tolerance_mm is None else tolerance_mm
    max_off = min(30.0, 0.35 * spacing) if max_offset_mm is None else max_offset_mm
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(axis_point, dtype=np.float64)
    a = np.asarray(axis_direction, dtype=np.float64)
    a = a / np.linalg.norm(a)
    n = p.shape[0]
    if n > 4 * len(specs) + 8:
        raise ValueError(f"{n} points for a blade of {len(specs)} markers: not a blade")
    e1, e2 = _plane_basis(a)
    q = np.column_stack([p @ e1, p @ e2])
    radius = np.hypot(q[:, 0], q[:, 1])
    reasons: Counter[str] = Counter()
    if n == 0:
        return IdAssignment(np.zeros(0, dtype=np.int64), radius, 0.0, {}, tuple(int(i) for i in id_of))
    signs = (1.0, -1.0) if chord_sign is None else (float(chord_sign),)
    # The line's direction: first all points', then the points the match puts on one chord line.
    u = _line_direction(q) if n >= 2 else q[0] / max(float(radius[0]), 1e-9)
    best: tuple[float, NDArray[np.intp], FloatArray, tuple[float, float], float] | None = None
    tied = False
    for sign in signs:
        uu = u
        for _ in range(2):
            r = q @ uu
            y = q @ np.array([-uu[1], uu[0]])  # a x u in the plane basis (e1, e2, a right-handed)
            score, nearest, near, shift = _match(r, y, nom_r, nom_c, sign, tol, max_off)
            ok = near <= tol
            # Refit the direction on the matched points of the most populated chord line.
            if ok.sum() >= 2:
                counts = Counter(float(nom_c[j]) for j in nearest[ok])
                main = max(counts, key=lambda c: counts[c])
                line = ok & (nom_c[nearest] == main)
                if line.sum() >= 2:
                    uu = _line_direction(q[line])
        if best is None or score > best[0] + 0.5:
            best, tied = (score, nearest, near, shift, sign), False
        elif abs(score - best[0]) <= 0.5:
            tied = True
    assert best is not None
    score, nearest, near, shift, sign = best
    ids = np.zeros(n, dtype=np.int64)
    if tied:
        reasons["chord_ambiguous"] += n
        return IdAssignment(np.full(n, -1, dtype=np.int64), radius, shift[0], dict(reasons),
                            tuple(int(i) for i in id_of), np.zeros(n, dtype=bool))  # fmt: skip
    close = near <= tol
    reasons["extra"] += int((~close).sum())
    claimed = Counter(int(k) for k in nearest[close])
    for i in np.flatnonzero(close):
        k = int(nearest[i])
        if claimed[k] > 1:
            reasons["duplicate"] += 1
        else:
            ids[i] = k + 1
    _order_per_line(ids, radius, nom_c, reasons)
    seen = {int(i) - 1 for i in ids if i}
    missing = tuple(int(id_of[k]) for k in range(id_of.size) if k not in seen)
    out = np.where(ids > 0, id_of[np.maximum(ids, 1) - 1], -1).astype(np.int64)
    return IdAssignment(out, radius, shift[0], {k: v for k, v in reasons.items() if v}, missing, ids > 0)


def _order_per_line(
    ids: NDArray[np.int64], radius: FloatArray, nom_c: FloatArray, reasons: Counter[str]
) -> None:
    """On each chord line of the layout, unset ids whose layout rank breaks the order of the points'
    radii (in place). ``ids`` are layout indices + 1, the layout sorted by (chord, radius)."""
    given = np.flatnonzero(ids)
    for c in np.unique(nom_c[ids[given] - 1]):
        idx = given[nom_c[ids[given] - 1] == c]
        if idx.size < 3:
            continue
        idx = idx[np.argsort(radius[idx], kind="stable")]
        keep = _longest_increasing(ids[idx])
        drop = np.setdiff1d(np.arange(idx.size), np.array(keep, dtype=np.intp))
        if drop.size:
            ids[idx[drop]] = 0
            reasons["order"] += int(drop.size)
