"""Rectification and left-right matching of the markers of one blade.

After rectification (``cv2.stereoRectify``) the image of a point has the same row in both
views, up to calibration and centre errors. Markers of one blade lie on a line; when that
line runs along the baseline, every marker shares one row and rows alone cannot pair them.
So markers are paired by their ORDER along the blade line: a disparity model linear along
the line (the blade is straight and nearly level, so its depth, hence its disparity,
changes slowly and evenly from hub to tip) is found by consensus from pairs of
neighbouring candidate matches, and each left marker takes the right marker that it
predicts. Gaps (missing or extra detections in either view) cost nothing but a pair.
Points are rectified, never images: a 2048 x 2048 remap would cost more than the rest.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True)
class Rectification:
    """``cv2.stereoRectify`` of a calibration: R1, R2 (3, 3), P1, P2 (3, 4), Q (4, 4) and the cameras."""

    K1: FloatArray
    d1: FloatArray
    K2: FloatArray
    d2: FloatArray
    R: FloatArray
    T: FloatArray
    R1: FloatArray
    R2: FloatArray
    P1: FloatArray
    P2: FloatArray
    Q: FloatArray
    image_size: tuple[int, int]

    @classmethod
    def from_calibration(cls, calibration: Calibration) -> Rectification:
        k1, d1 = calibration.left.K_array, calibration.left.dist_array
        k2, d2 = calibration.right.K_array, calibration.right.dist_array
        r, t = calibration.R_array, calibration.T_array
        r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
            k1,
            d1,
            k2,
            d2,
            calibration.image_size,
            r,
            t.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=-1,
        )
        if abs(p2[1, 3]) > abs(p2[0, 3]):
            raise ValueError(
                "the baseline is vertical in the rectified images; only a side-by-side rig is supported"
            )

        def f(x: NDArray[np.generic]) -> FloatArray:
            return np.asarray(x, dtype=np.float64)

        return cls(
            K1=f(k1),
            d1=f(d1),
            K2=f(k2),
            d2=f(d2),
            R=f(r),
            T=f(t),
            R1=f(r1),
            R2=f(r2),
            P1=f(p1),
            P2=f(p2),
            Q=f(q),
            image_size=calibration.image_size,
        )

    def disparity_px(self, depth_mm: float) -> float:
        """Rectified disparity (px) of a point ``depth_mm`` in front of the rig: f B / Z."""
        return float(abs(self.P2[0, 3]) / depth_mm)

    def match_options(self, near_mm: float, far_mm: float, **changes: Any) -> MatchOptions:
        """Matching options whose disparity window covers depths ``near_mm`` to ``far_mm``.

        A depth prior settles the one case order cannot: a blade along the baseline seen
        with different markers missing at its two ends in the two views.
        """
        return MatchOptions(
            min_disparity_px=self.disparity_px(far_mm), max_disparity_px=self.disparity_px(near_mm), **changes
        )

    def rectify_left(self, uv: FloatArray) -> FloatArray:
        """(N, 2) rectified px (x, y) of (N, 2) distorted left-image px."""
        return _rectify(uv, self.K1, self.d1, self.R1, self.P1)

    def rectify_right(self, uv: FloatArray) -> FloatArray:
        """(N, 2) rectified px (x, y) of (N, 2) distorted right-image px."""
        return _rectify(uv, self.K2, self.d2, self.R2, self.P2)


def _rectify(uv: FloatArray, k: FloatArray, d: FloatArray, r: FloatArray, p: FloatArray) -> FloatArray:
    pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    if pts.shape[0] == 0:
        return np.zeros((0, 2))
    out = cv2.undistortPoints(
        pts, k, d, R=r, P=p, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)
    )
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class MatchOptions:
    """Tolerances of :func:`match_markers`, rectified pixels."""

    max_dy_px: float = 1.5  # epipolar: |y_left - y_right|
    dy_sigmas: float = 4.0  # ... or this many sigmas of the difference, if larger
    disparity_tol_px: float = 3.0  # a pair against the blade's disparity model
    min_disparity_px: float = 1.0
    max_disparity_px: float = 4000.0
    # Change of disparity per pixel along the blade line: a blade at roughly one depth
    # stays far below 0.5; a segment running away from the cameras needs more.
    max_disparity_slope: float = 0.5
    # The layout's spacing of neighbouring markers (mm), if known: it settles the alignments
    # that order and rows cannot (a blade along the baseline, a marker missing at one end
    # of one view), since a pairing shifted by one marker puts the blade at the wrong depth
    # and so scales its 3D spacing by the ratio of the disparities.
    pitch_mm: float | None = None


@dataclass(frozen=True)
class Matches:
    """Pairs (K,) of left and right detection indices, ordered along the blade line; refusals by reason."""

    left: IntArray
    right: IntArray
    rejected: dict[str, int]


def blade_direction(points: FloatArray) -> FloatArray:
    """(2,) unit direction of the line through (N, 2) points, oriented towards +x (or +y if vertical)."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] < 2:
        return np.array([1.0, 0.0])
    q = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    u = vt[0]
    if u[0] < -1e-9 or (abs(u[0]) <= 1e-9 and u[1] < 0):
        u = -u
    return np.asarray(u, dtype=np.float64)


def match_markers(
    left: FloatArray,
    right: FloatArray,
    *,
    sigma_left: FloatArray | None = None,
    sigma_right: FloatArray | None = None,
    options: MatchOptions | None = None,
    Q: FloatArray | None = None,
) -> Matches:
    """Left-right pairs of rectified marker centres (N, 2) and (M, 2) px; see the module docstring.

    Refusal reasons: ``no_epipolar_partner`` (nothing on the other view's row within the
    tolerance), ``off_blade_model`` (partners exist but none fits the blade's disparity),
    ``ambiguous`` (two alignments along the blade explain the views equally well).
    Counts are of detections, left and right together. ``Q`` (4, 4), the rectification's
    reprojection matrix, with ``options.pitch_mm`` lets equal alignments be told apart.
    """
    opts = options or MatchOptions()
    lp = np.asarray(left, dtype=np.float64).reshape(-1, 2)
    rp = np.asarray(right, dtype=np.float64).reshape(-1, 2)
    n, m = lp.shape[0], rp.shape[0]
    sl = np.zeros(n) if sigma_left is None else np.asarray(sigma_left, dtype=np.float64).reshape(n)
    sr = np.zeros(m) if sigma_right is None else np.asarray(sigma_right, dtype=np.float64).reshape(m)
    rejected: Counter[str] = Counter()
    empty = np.zeros(0, dtype=np.intp)
    if n == 0 or m == 0:
        if n + m:
            rejected["no_epipolar_partner"] += n + m
        return Matches(empty, empty, dict(rejected))
    dy = lp[:, None, 1] - rp[None, :, 1]
    disp = lp[:, None, 0] - rp[None, :, 0]
    tol = np.maximum(opts.max_dy_px, opts.dy_sigmas * np.hypot(sl[:, None], sr[None, :]))
    cand = (np.abs(dy) <= tol) & (disp >= opts.min_disparity_px) & (disp <= opts.max_disparity_px)
    no_partner_l = ~cand.any(axis=1)
    no_partner_r = ~cand.any(axis=0)
    rejected["no_epipolar_partner"] += int(no_partner_l.sum() + no_partner_r.sum())
    u = blade_direction(lp[~no_partner_l] if (~no_partner_l).sum() >= 2 else lp)
    s_l = lp @ u
    ii, jj = np.nonzero(cand)
    if ii.size == 0:
        return Matches(empty, empty, {k: v for k, v in rejected.items() if v})
    if np.all(cand.sum(axis=1) <= 1) and np.all(cand.sum(axis=0) <= 1) and ii.size < 2:
        pairs_l, pairs_r = ii, jj
    else:
        pairs_l, pairs_r, amb = _consensus(ii, jj, s_l, disp[ii, jj], lp, rp, u, opts, Q)
        if amb:
            rejected["ambiguous"] += int((~no_partner_l).sum() + (~no_partner_r).sum())
            return Matches(empty, empty, {k: v for k, v in rejected.items() if v})
    order = np.argsort(s_l[pairs_l], kind="stable")
    pairs_l, pairs_r = pairs_l[order], pairs_r[order]
    off_l = int((~no_partner_l).sum()) - pairs_l.size
    off_r = int((~no_partner_r).sum()) - pairs_r.size
    rejected["off_blade_model"] += off_l + off_r
    return Matches(pairs_l.astype(np.intp), pairs_r.astype(np.intp), {k: v for k, v in rejected.items() if v})


def _consensus(
    ii: IntArray,
    jj: IntArray,
    s_l: FloatArray,
    d: FloatArray,
    lp: FloatArray,
    rp: FloatArray,
    u: FloatArray,
    opts: MatchOptions,
    Q: FloatArray | None,
) -> tuple[IntArray, IntArray, bool]:
    """Pairs agreeing with the best disparity model d(s) = a + b s, and whether it is ambiguous."""
    s_r = rp @ u
    # Rank of each detection along the line in its own view, to pair neighbours in order.
    rank_l = np.empty(lp.shape[0], dtype=np.intp)
    rank_l[np.argsort(s_l, kind="stable")] = np.arange(lp.shape[0])
    rank_r = np.empty(rp.shape[0], dtype=np.intp)
    rank_r[np.argsort(s_r, kind="stable")] = np.arange(rp.shape[0])
    ri, rj = rank_l[ii], rank_r[jj]
    gi = ri[None, :] - ri[:, None]
    gj = rj[None, :] - rj[:, None]
    hyp = (gi >= 1) & (gi <= 2) & (gj >= 1) & (gj <= 2)
    hp, hq = np.nonzero(hyp)
    sp = s_l[ii]
    if hp.size == 0:
        # One candidate pair only (or none in order): a constant disparity from each pair.
        a = d[:, None]
        b = np.zeros_like(a)
    else:
        ds = sp[hq] - sp[hp]
        b = ((d[hq] - d[hp]) / np.where(np.abs(ds) > 1e-9, ds, 1e-9))[:, None]
        a = (d[hp] - b[:, 0] * sp[hp])[:, None]
        sane = np.abs(b[:, 0]) < opts.max_disparity_slope
        a, b = a[sane], b[sane]
        if a.shape[0] == 0:
            a, b = d[:, None], np.zeros((d.size, 1))
    resid = np.abs(d[None, :] - (a + b * sp[None, :]))
    inl = resid <= opts.disparity_tol_px
    score = inl.sum(axis=1) - 1e-3 * np.where(inl, resid, 0.0).sum(axis=1) / opts.disparity_tol_px
    best = int(np.argmax(score))
    chosen = inl[best]
    # Ambiguity: another hypothesis as good that pairs some left detection differently.
    strong = np.flatnonzero(inl.sum(axis=1) == inl[best].sum())
    rivals = [
        int(h)
        for h in strong
        if np.any(inl[h] & ~chosen) and abs(float(a[h, 0] - a[best, 0])) > opts.disparity_tol_px
    ]
    if rivals:
        if opts.pitch_mm is None or Q is None:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), True
        # The layout's pitch decides: the spacing of each alignment's 3D points (one entry
        # per distinct alignment; many hypotheses give the same pairs).
        distinct: dict[bytes, int] = {}
        for h in (best, *rivals):
            distinct.setdefault(inl[h].tobytes(), h)
        options_h = list(distinct.values())
        errs = np.array([_pitch_error(ii[inl[h]], d[inl[h]], s_l, lp, Q, opts.pitch_mm) for h in options_h])
        order = np.argsort(errs)
        if not (errs[order[0]] < 0.03 and errs[order[1]] > 2.0 * errs[order[0]] + 0.02):
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), True
        best = options_h[int(order[0])]
        chosen = inl[best]
    idx = np.flatnonzero(chosen)
    r = resid[best, idx]
    # One partner per detection: the smallest residual wins.
    keep: list[int] = []
    used_l: set[int] = set()
    used_r: set[int] = set()
    for k in idx[np.argsort(r, kind="stable")]:
        if int(ii[k]) in used_l or int(jj[k]) in used_r:
            continue
        used_l.add(int(ii[k]))
        used_r.add(int(jj[k]))
        keep.append(int(k))
    kk = np.array(sorted(keep), dtype=np.intp)
    return ii[kk], jj[kk], False


def _pitch_error(
    left_idx: IntArray, d: FloatArray, s_l: FloatArray, lp: FloatArray, Q: FloatArray, pitch_mm: float
) -> float:
    """|median spacing of consecutive 3D points - pitch| / pitch for one alignment (inf if < 3 points)."""
    if left_idx.size < 3:
        return float("inf")
    order = np.argsort(s_l[left_idx])
    x, y = lp[left_idx[order], 0], lp[left_idx[order], 1]
    h = np.stack([x, y, d[order], np.ones_like(x)], axis=1) @ Q.T
    pts = h[:, :3] / h[:, 3:4]
    spacing = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return float(abs(np.median(spacing) - pitch_mm) / pitch_mm)
