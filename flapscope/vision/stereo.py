"""Rectification and left-right matching of the markers of one blade.

After rectification (``cv2.stereoRectify``) the image of a point lies on the same epipolar
line in both views, up to calibration and centre errors: the same row for a side-by-side
rig, the same column for a rig whose baseline is vertical in the images. Matching works in
the *epipolar frame* of :class:`Rectification`: rectified pixels turned so that the first
coordinate runs along the baseline, signed so that the disparity ``d = e_left - e_right`` of
a point in front of the rig is positive (whichever camera is on which side), and the second
coordinate is the shared line. Nothing here assumes which way the baseline runs.

Markers of one blade lie on a line; when that line runs along the baseline, every marker
shares one epipolar line and lines alone cannot pair them. So markers are paired by their
ORDER along the blade line: a disparity model linear along the line (for points on a plane,
1/Z and so the disparity are affine in the image) is found by consensus from pairs of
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
class EpipolarCamera:
    """The rectified left camera in the epipolar frame: focal ``f_px``, principal point
    ``centre_px`` (2,) in epipolar coordinates, and ``fb_px_mm`` = f x baseline, so that a
    point at rectified depth Z has disparity ``fb_px_mm / Z``."""

    f_px: float
    centre_px: tuple[float, float]
    fb_px_mm: float

    def points_mm(self, e_left: FloatArray, disparity_px: FloatArray) -> FloatArray:
        """(N, 3) mm, a frame congruent to the rectified one (distances hold), of (N, 2)
        epipolar left positions and (N,) disparities."""
        z = self.fb_px_mm / np.asarray(disparity_px, dtype=np.float64)
        e = np.asarray(e_left, dtype=np.float64).reshape(-1, 2)
        x = (e[:, 0] - self.centre_px[0]) * z / self.f_px
        y = (e[:, 1] - self.centre_px[1]) * z / self.f_px
        return np.stack([x, y, z], axis=1)


@dataclass(frozen=True)
class Rectification:
    """``cv2.stereoRectify`` of a calibration: R1, R2 (3, 3), P1, P2 (3, 4), Q (4, 4) and the cameras.

    ``axis`` is the rectified image axis the baseline runs along (0: x, a side-by-side rig;
    1: y, a rig one above the other) and ``sign`` (+1 or -1) the sign that makes disparities
    along it positive; both come from P2, never from an assumed layout.
    """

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
    axis: int = 0
    sign: float = 1.0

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
        axis = 1 if abs(p2[1, 3]) > abs(p2[0, 3]) else 0
        if abs(float(p2[axis, 3])) <= 0.0:
            raise ValueError("the calibration's baseline T is zero: the two cameras are at one place")
        # The right camera's image of a point at depth Z is shifted by P2[axis, 3] / Z along the
        # baseline axis; the disparity (left minus right) is positive with the opposite sign.
        sign = -1.0 if p2[axis, 3] > 0 else 1.0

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
            axis=axis,
            sign=sign,
        )

    @property
    def epipolar_camera(self) -> EpipolarCamera:
        """The rectified left camera in the epipolar frame (see the module docstring)."""
        c = (float(self.P1[0, 2]), float(self.P1[1, 2]))
        along, across = c[self.axis], c[1 - self.axis]
        return EpipolarCamera(
            float(self.P1[0, 0]), (self.sign * along, across), abs(float(self.P2[self.axis, 3]))
        )

    def disparity_px(self, depth_mm: float) -> float:
        """Rectified disparity (px) of a point ``depth_mm`` in front of the rig: f B / Z."""
        return float(abs(self.P2[self.axis, 3]) / depth_mm)

    def depth_mm(self, disparity_px: FloatArray | float) -> FloatArray:
        """Rectified depth Z (mm) of a disparity (px): f B / d."""
        return np.asarray(abs(float(self.P2[self.axis, 3])) / np.asarray(disparity_px, dtype=np.float64))

    def match_options(self, near_mm: float, far_mm: float, **changes: Any) -> MatchOptions:
        """Matching options whose disparity window covers rectified depths ``near_mm`` to ``far_mm``.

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

    def to_epipolar(self, rectified: FloatArray) -> FloatArray:
        """(N, 2) epipolar coordinates (along the baseline, signed; across) of (N, 2) rectified px."""
        r = np.asarray(rectified, dtype=np.float64).reshape(-1, 2)
        return np.stack([self.sign * r[:, self.axis], r[:, 1 - self.axis]], axis=1)

    def epipolar_left(self, uv: FloatArray) -> FloatArray:
        """(N, 2) epipolar coordinates of (N, 2) distorted left-image px."""
        return self.to_epipolar(self.rectify_left(uv))

    def epipolar_right(self, uv: FloatArray) -> FloatArray:
        """(N, 2) epipolar coordinates of (N, 2) distorted right-image px."""
        return self.to_epipolar(self.rectify_right(uv))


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
    """Tolerances of :func:`match_markers`, pixels of the epipolar frame."""

    max_dy_px: float = 1.5  # epipolar: |across_left - across_right|
    dy_sigmas: float = 4.0  # ... or this many sigmas of the difference, if larger
    disparity_tol_px: float = 3.0  # a pair against the blade's disparity model
    min_disparity_px: float = 1.0
    max_disparity_px: float = 4000.0
    # Change of disparity per pixel along the blade line. On a plane at distance c whose
    # normal is theta off the optical axis it is at most B sin(theta) / c (0.04 on the
    # paper's rig); :func:`flapscope.vision.scene` sets it from the measured scene.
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
    camera: EpipolarCamera | None = None,
) -> Matches:
    """Left-right pairs of marker centres (N, 2) and (M, 2), epipolar-frame px; see the module docstring.

    Refusal reasons: ``no_epipolar_partner`` (nothing on the other view's row within the
    tolerance), ``off_blade_model`` (partners exist but none fits the blade's disparity),
    ``ambiguous`` (two alignments along the blade explain the views equally well).
    Counts are of detections, left and right together. ``camera``, the rectification's
    :attr:`Rectification.epipolar_camera`, with ``options.pitch_mm`` lets equal alignments be
    told apart.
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
        pairs_l, pairs_r, amb = _consensus(ii, jj, s_l, disp[ii, jj], lp, rp, u, opts, camera)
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
    camera: EpipolarCamera | None,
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
        if opts.pitch_mm is None or camera is None:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), True
        # The layout's pitch decides: the spacing of each alignment's 3D points (one entry
        # per distinct alignment; many hypotheses give the same pairs).
        distinct: dict[bytes, int] = {}
        for h in (best, *rivals):
            distinct.setdefault(inl[h].tobytes(), h)
        options_h = list(distinct.values())
        errs = np.array(
            [_pitch_error(ii[inl[h]], d[inl[h]], s_l, lp, camera, opts.pitch_mm) for h in options_h]
        )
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
    left_idx: IntArray,
    d: FloatArray,
    s_l: FloatArray,
    lp: FloatArray,
    camera: EpipolarCamera,
    pitch_mm: float,
) -> float:
    """|median spacing of consecutive 3D points - pitch| / pitch for one alignment (inf if < 3 points)."""
    if left_idx.size < 3:
        return float("inf")
    order = np.argsort(s_l[left_idx])
    pts = camera.points_mm(lp[left_idx[order]], d[order])
    spacing = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return float(abs(np.median(spacing) - pitch_mm) / pitch_mm)
