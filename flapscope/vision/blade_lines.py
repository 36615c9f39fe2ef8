"""Several marked blades in one frame: each image's markers grouped by blade line, and matched
blade line to blade line.

:func:`flapscope.vision.stereo.match_markers` pairs the markers of ONE blade by their order
along its line. With several marked blades a frame shows several lines radiating from the
hub (two of them collinear through it when blades are opposite), so each image's markers
are first grouped into blade lines, then each left line is matched to the right line it
pairs with, one line at a time:

1. Grouping (:func:`blade_groups`): markers of one blade are a layout spacing apart, those of
   two blades at least the distance between their nearest markers (:class:`BladeSplit`, from
   the layout: never less than 2 r_min sin(180 deg / B) for B blades). Two detections closer
   than ``link_mm`` at their image scale (a marker's major axis over its diameter: the scale
   a marker is seen at, unforeshortened) are linked, and a group is what the links join
   (single linkage). ``link_mm`` lies between the two distances: three of the blade's largest
   spacings (so a missing marker or two do not split a blade), at most half the distance
   between blades. A blade split anyway by a longer gap gives two groups, which stage 2 puts
   back together by their azimuth.
2. Pairing (:func:`match_blades`): every left group against every right group whose
   epipolar lines overlap, by :func:`match_markers` within the scene's depth window; the
   pairings that explain the most markers are kept first, each detection used once. A
   pairing must explain at least half the smaller of its two groups (a blade whose line
   crosses another's rows meets it in a pair or two at most). A blade hidden in one image
   simply pairs with nothing: the frame keeps the others.

Each pair carries its group: the index of the left-right pairing it came from.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Campaign
from flapscope.vision.stereo import EpipolarCamera, MatchOptions, match_markers

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True)
class BladeSplit:
    """How a campaign's marked blades keep apart: ``link_mm``, the distance (mm at a marker's
    image scale) below which two markers may be one blade's; ``diameter_mm``, the markers'
    diameter (the image scale is a marker's major axis over it); ``blades``, how many are marked.
    """

    link_mm: float
    diameter_mm: float
    blades: int

    @classmethod
    def of_campaign(cls, campaign: Campaign) -> BladeSplit | None:
        """The split of a campaign with several marked blades (None for one)."""
        marked = campaign.marked_blades
        if len(marked) < 2:
            return None
        n_blades = campaign.rotor.blade_count
        radii = {b: np.sort([m.radius_mm for m in campaign.markers if m.blade == b]) for b in marked}
        gaps = [float(np.diff(r).max()) for r in radii.values() if r.size > 1]
        gap = max(gaps) if gaps else float(min(r.min() for r in radii.values()))
        apart = math.inf
        for a, b in itertools.combinations(marked, 2):
            angle = math.radians(360.0 * ((b - a) % n_blades) / n_blades)
            ra, rb = radii[a][:, None], radii[b][None, :]
            d = np.sqrt(np.maximum(ra * ra + rb * rb - 2.0 * ra * rb * math.cos(angle), 0.0))
            apart = min(apart, float(d.min()))
        link = max(1.5 * gap, min(3.0 * gap, 0.5 * apart))
        diameter = float(np.median([m.diameter_mm for m in campaign.markers]))
        return cls(link_mm=link, diameter_mm=diameter, blades=len(marked))


def blade_groups(points_px: FloatArray, scale_px_per_mm: FloatArray, link_mm: float) -> list[IntArray]:
    """The (N, 2) image points (px) grouped by blade line: index arrays, largest group first.

    ``scale_px_per_mm`` (N,): each point's image scale; two points are linked when they are
    closer than ``link_mm`` at their mean scale (see the module docstring).
    """
    p = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    if n == 0:
        return []
    s = np.asarray(scale_px_per_mm, dtype=np.float64).reshape(n)
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    linked = d <= link_mm * 0.5 * (s[:, None] + s[None, :])
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    for i, j in zip(*np.nonzero(np.triu(linked, 1)), strict=True):
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([root(i) for i in range(n)])
    groups = [np.flatnonzero(roots == r).astype(np.intp) for r in np.unique(roots)]
    return sorted(groups, key=lambda g: (-g.size, int(g[0])))


@dataclass(frozen=True)
class BladeMatches:
    """Pairs (K,) of left and right detection indices, each with its group (K,): the pairing
    of blade lines it came from (0, 1, ...); within a group ordered along the blade line."""

    left: IntArray
    right: IntArray
    group: NDArray[np.int64]
    rejected: dict[str, int]


def match_blades(
    left: FloatArray,
    right: FloatArray,
    *,
    scale_left: FloatArray,
    scale_right: FloatArray,
    split: BladeSplit,
    sigma_left: FloatArray | None = None,
    sigma_right: FloatArray | None = None,
    options: MatchOptions | None = None,
    camera: EpipolarCamera | None = None,
) -> BladeMatches:
    """Left-right pairs of several blades' marker centres (N, 2), (M, 2), epipolar-frame px.

    ``scale_left``/``scale_right``: each detection's image scale (px per mm). Refusals:
    ``no_blade_partner`` (detections of a blade line that pairs with no line of the other
    view), plus :func:`match_markers`' reasons within the pairings kept.
    """
    opts = options or MatchOptions()
    lp = np.asarray(left, dtype=np.float64).reshape(-1, 2)
    rp = np.asarray(right, dtype=np.float64).reshape(-1, 2)
    n, m = lp.shape[0], rp.shape[0]
    sl = np.zeros(n) if sigma_left is None else np.asarray(sigma_left, dtype=np.float64).reshape(n)
    sr = np.zeros(m) if sigma_right is None else np.asarray(sigma_right, dtype=np.float64).reshape(m)
    groups_l = blade_groups(lp, scale_left, split.link_mm)
    groups_r = blade_groups(rp, scale_right, split.link_mm)
    tol = opts.max_dy_px + opts.dy_sigmas * float(max(sl.max(initial=0.0), sr.max(initial=0.0)))
    candidates: list[tuple[int, float, IntArray, IntArray, dict[str, int]]] = []
    for gl, gr in itertools.product(groups_l, groups_r):
        lo_l, hi_l = float(lp[gl, 1].min()), float(lp[gl, 1].max())
        lo_r, hi_r = float(rp[gr, 1].min()), float(rp[gr, 1].max())
        if lo_l > hi_r + tol or lo_r > hi_l + tol:
            continue  # their epipolar lines do not overlap
        mm = match_markers(lp[gl], rp[gr], sigma_left=sl[gl], sigma_right=sr[gr], options=opts, camera=camera)
        k = int(mm.left.size)
        if k == 0 or k < 0.5 * min(gl.size, gr.size):
            continue
        d = lp[gl[mm.left]] - rp[gr[mm.right]]
        candidates.append((k, float(np.mean(np.abs(d[:, 1]))), gl[mm.left], gr[mm.right], mm.rejected))
    candidates.sort(key=lambda c: (-c[0], c[1]))
    used_l: set[int] = set()
    used_r: set[int] = set()
    out_l: list[IntArray] = []
    out_r: list[IntArray] = []
    out_g: list[NDArray[np.int64]] = []
    rejected: Counter[str] = Counter()
    for k, _, li, ri, why in candidates:
        if used_l.intersection(li.tolist()) or used_r.intersection(ri.tolist()):
            continue
        used_l.update(li.tolist())
        used_r.update(ri.tolist())
        out_g.append(np.full(k, len(out_l), dtype=np.int64))
        out_l.append(li)
        out_r.append(ri)
        for reason, count in why.items():
            rejected[reason] += count
    unpaired = (n - len(used_l)) + (m - len(used_r))
    if unpaired:
        rejected["no_blade_partner"] += unpaired
    if not out_l:
        e = np.zeros(0, dtype=np.intp)
        return BladeMatches(e, e.copy(), np.zeros(0, dtype=np.int64), dict(rejected))
    return BladeMatches(
        np.concatenate(out_l).astype(np.intp),
        np.concatenate(out_r).astype(np.intp),
        np.concatenate(out_g),
        {k: v for k, v in rejected.items() if v},
    )


def group_lines(points: FloatArray, group: NDArray[np.int64] | None) -> Sequence[FloatArray]:
    """The (n_g, D) points of each group (all points as one line when ``group`` is None)."""
    p = np.asarray(points, dtype=np.float64)
    if group is None:
        return [p]
    return [p[group == g] for g in np.unique(group)]


__all__ = ["BladeMatches", "BladeSplit", "blade_groups", "group_lines", "match_blades"]
