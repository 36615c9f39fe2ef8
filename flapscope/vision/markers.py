"""Circular markers in a frame: cheap global candidates, sub-pixel centres in small windows.

1. Candidates: a strided view of the frame (every ``stride``-th pixel, 1/16 of the data at
   stride 4), a morphological top-hat (bright blobs smaller than its kernel over the local
   background, whatever that background is), a small erosion, a threshold and external
   contours. This is the only pass over the whole frame and costs ~0.3 ms at 2048 x 2048.
2. Centres: windows around the candidates, stacked by size, measured by
   :func:`flapscope.vision.centres.estimate_centres` (all windows of a size at once).
3. Refusals: blobs that are not projected disks (too small or large, too elongated, edge
   points off an ellipse, too little contrast, cut by the image edge) are counted by reason.
   A blob that fails as one disk but is as wide and as bright as the frame's markers gets a
   second look (:mod:`flapscope.vision.touching`): two or three touching markers are split
   by a marker-controlled watershed (the paper's way) and each is measured from its own edge
   points, RANSAC dropping those near the contact; a marker partly hidden by a dark edge is
   measured from the arc that remains when at least 70 % of it lies on one ellipse of the
   frame's marker size and nothing bright bends that arc outwards (a glint on the rim).
   Anything else stays refused: a centre is either within a few hundredths of a pixel or
   not reported.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.vision.centres import CentreEstimates, estimate_centres, extract_windows
from flapscope.vision.detections import Detections
from flapscope.vision.edges import N_RAYS
from flapscope.vision.options import DetectOptions
from flapscope.vision.touching import split_touching

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8] | NDArray[np.uint16]

WINDOW_SIZES = (20, 24, 28, 32, 36, 40, 48, 56, 64, 80, 96, 128)


@dataclass(frozen=True)
class Candidates:
    """Blobs of the global pass: centres (K, 2) px (x, y), sizes (K,) px (largest bbox side)."""

    centres: FloatArray
    sizes: FloatArray


def find_candidates(image: Image, options: DetectOptions) -> Candidates:
    """Bright blobs of ``image`` (H, W) from its strided view; see the module docstring."""
    s = options.stride
    small = np.ascontiguousarray(image[::s, ::s])
    # The kernel outgrows the largest marker well, so markers pass whole; larger bright
    # regions (sky between blades) vanish, smaller ones are refused by size below.
    k = int(np.ceil(1.8 * options.max_diameter_px / s)) + 2
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    tophat = cv2.morphologyEx(small, cv2.MORPH_TOPHAT, kernel)  # type: ignore[arg-type]
    # Eroding the top-hat drops the one- or two-sample lines it leaves along slanted edges
    # of large bright regions (a square kernel cannot fit a slanted edge's corner).
    e = int(np.clip(np.floor(options.min_diameter_px / s), 1, 3))
    if e > 1:
        tophat = cv2.erode(tophat, np.ones((e, e), np.uint8))
    _, binary = cv2.threshold(tophat, options.min_contrast_dn, 1, cv2.THRESH_BINARY)
    binary = binary.astype(np.uint8, copy=False)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return Candidates(np.zeros((0, 2)), np.zeros(0))
    boxes = np.array([cv2.boundingRect(c) for c in contours], dtype=np.float64)
    centres = (boxes[:, :2] + (boxes[:, 2:] - 1) / 2.0) * s  # a centred odd kernel shifts nothing
    sizes = (np.maximum(boxes[:, 2], boxes[:, 3]) + e - 1) * s  # undo the erosion
    return Candidates(centres, sizes)


def _window_size(size_px: float, options: DetectOptions) -> int:
    """The smallest stock window holding a blob of ``size_px``, its ring and the seed's error."""
    need = size_px + 2 * (2.5 * options.blur_hint_px + 2.3) + options.stride / 2 + 1
    for w in WINDOW_SIZES:
        if w >= need:
            return w
    return WINDOW_SIZES[-1]


def _buckets(sizes: NDArray[np.intp]) -> NDArray[np.intp]:
    """Window size per candidate: one batched call when the largest window is not much bigger than
    the median's (a few pixels more cost less than a second call), else the median's and the largest."""
    main = int(np.median(sizes))
    top = int(sizes.max())
    if top <= main + 8:
        return np.full_like(sizes, top)
    return np.where(sizes <= main, main, top)


def _judge(est: CentreEstimates, inside: NDArray[np.bool_], options: DetectOptions) -> NDArray[np.object_]:
    """Reason (M,) each estimate is refused, or '' when it is accepted. The first failed test wins."""
    reason = np.full(est.ok.shape[0], "", dtype=object)
    # Edge-point noise expected from the image noise and the edge slope (erf of sigma blur).
    # The noise is the batch's typical one: a window whose ring holds a glint or an edge
    # measures more "noise", which must not loosen its own shape check.
    noise = np.minimum(est.noise, 1.5 * float(np.median(est.noise)))
    slope = est.contrast / (options.blur_hint_px * np.sqrt(2.0 * np.pi))
    edge_sigma = noise / np.maximum(slope, 1e-9)
    dev_limit = np.maximum(options.max_edge_dev_px, options.max_edge_dev_sigmas * edge_sigma)
    ratio = est.axes[:, 1] / np.maximum(est.axes[:, 0], 1e-9)
    tests: list[tuple[str, NDArray[np.bool_]]] = [
        ("image_edge", ~inside),
        ("low_contrast", est.contrast < options.min_snr * est.noise),
        ("fit_failed", ~est.ok),
        ("too_small", est.axes[:, 0] < options.min_diameter_px),
        ("too_large", est.axes[:, 0] > options.max_diameter_px),
        ("elongated", ratio < options.min_axis_ratio),
        ("not_elliptical", est.edge_dev > dev_limit),
        # Something bright right outside the blob (sky past a near edge, a neighbour): its
        # blur reaches into the mask, where it would pull the centre.
        ("bright_surround", est.ring_bright > 0.1),
        # The moments and the edge disagree on the centre beyond their noise: light inside
        # the mask that is not the marker's (a glint beside it, a bright edge close by).
        (
            "asymmetric",
            est.edge_shift
            > np.maximum(0.05, 4.0 * np.hypot(est.sigma_px, edge_sigma * np.sqrt(2.0 / N_RAYS))),
        ),
    ]
    for name, bad in tests:
        reason[(reason == "") & bad] = name
    return reason


def detect_markers(image: Image, options: DetectOptions | None = None) -> Detections:
    """Sub-pixel centres of the bright circular markers of one frame, (H, W) uint8 or uint16."""
    return detect_markers_many([image], options)[0]


def detect_markers_many(images: Sequence[Image], options: DetectOptions | None = None) -> list[Detections]:
    """:func:`detect_markers` of several frames (a stereo pair) with their windows measured in one batch.

    Batching both images of a pair halves the fixed cost of the vectorised estimator.
    """
    opts = options or DetectOptions()
    for image in images:
        if image.ndim != 2:
            raise ValueError(f"expected a grayscale image (H, W), got shape {image.shape}")
    rejected: list[Counter[str]] = [Counter() for _ in images]
    # Windows of every image, tagged with the image they come from.
    tags: list[NDArray[np.intp]] = []
    centres: list[FloatArray] = []
    sizes_px: list[FloatArray] = []
    for k, image in enumerate(images):
        cand = find_candidates(image, opts)
        too_big = cand.sizes > opts.max_diameter_px + 2 * opts.stride
        rejected[k]["too_large"] += int(too_big.sum())
        tags.append(np.full(int((~too_big).sum()), k, dtype=np.intp))
        centres.append(cand.centres[~too_big])
        sizes_px.append(cand.sizes[~too_big])
    tag = np.concatenate(tags)
    cen_all = np.concatenate(centres).reshape(-1, 2)
    size_all = np.concatenate(sizes_px)
    parts: list[list[Detections]] = [[] for _ in images]
    failed: list[_FailedBlob] = []
    if tag.size:
        buckets = _buckets(np.array([_window_size(float(s), opts) for s in size_all], dtype=np.intp))
        for size in np.unique(buckets):
            idx = np.flatnonzero(buckets == size)
            pieces = [
                extract_windows(images[k], cen_all[idx[tag[idx] == k]], int(size)) for k in range(len(images))
            ]
            win = np.concatenate([p[0] for p in pieces])
            origins = np.concatenate([p[1] for p in pieces])
            inside = np.concatenate([p[2] for p in pieces])
            idx = np.concatenate([idx[tag[idx] == k] for k in range(len(images))])
            hint = size_all[idx] / 2.0 + opts.stride / 2.0 + 1.0
            est = estimate_centres(
                win, origins, method=opts.method, blur_hint_px=opts.blur_hint_px, radius_hint_px=hint
            )
            reason = _judge(est, inside, opts)
            good = reason == ""
            typical_noise = float(np.median(est.noise))
            for k in range(len(images)):
                sel = good & (tag[idx] == k)
                parts[k].append(
                    Detections(
                        est.centres[sel],
                        est.axes[sel],
                        est.angle_deg[sel],
                        est.contrast[sel],
                        est.residual[sel],
                        est.sigma_px[sel],
                    )
                )
            for i in np.flatnonzero(~good):
                k, r = int(tag[idx[i]]), str(reason[i])
                if opts.split_touching and inside[i] and r in ("not_elliptical", "elongated", "fit_failed"):
                    failed.append(
                        _FailedBlob(
                            image=k,
                            window=win[i],
                            origin=origins[i],
                            ground_dn=float(est.background[i]),
                            contrast_dn=float(est.contrast[i]),
                            # With the batch's typical noise, not a ring's inflated one.
                            noise_dn=min(float(est.noise[i]), 1.5 * typical_noise),
                            axes_px=est.axes[i],
                            reason=r,
                        )
                    )
                else:
                    rejected[k][r] += 1
    _split_failed(failed, parts, rejected, opts)
    return [_assemble(p, r) for p, r in zip(parts, rejected, strict=True)]


@dataclass(frozen=True)
class _FailedBlob:
    """A candidate that failed as one disk and may get a second look (:func:`_split_failed`)."""

    image: int  # index of its image in the batch
    window: NDArray[np.float32]  # (S, S) DN
    origin: NDArray[np.intp]  # (2,) px (x, y) of window[0, 0]
    ground_dn: float  # the background plane at the window's middle
    contrast_dn: float
    noise_dn: float
    axes_px: FloatArray  # (2,) px, full major and minor axes of its moment ellipse
    reason: str  # why it failed as one disk


@dataclass(frozen=True)
class _SingleMarkers:
    """What the failed blobs of one image are compared with: the median minor and major axes
    (px) and the contrast bounds (DN) of its single markers; ``known`` False when it has none
    and the bounds are the options' sizes."""

    minor_px: float
    major_px: float
    contrast_lo_dn: float
    contrast_hi_dn: float
    known: bool

    @classmethod
    def of(cls, parts: list[Detections], opts: DetectOptions) -> _SingleMarkers:
        ref = np.concatenate([p.axes for p in parts]) if parts else np.zeros((0, 2))
        if not ref.shape[0]:
            return cls(opts.min_diameter_px / 0.7, opts.max_diameter_px / 1.4, 0.0, np.inf, False)
        ref_c = float(np.median(np.concatenate([p.contrast for p in parts])))
        return cls(float(np.median(ref[:, 1])), float(np.median(ref[:, 0])), 0.6 * ref_c, 1.5 * ref_c, True)


def _hot_spot(window: NDArray[np.float32], ground: float, contrast: float, noise: float) -> bool:
    """Whether the blob holds a spot well above its plateau (the median of its bright pixels)."""
    v = window.astype(np.float64) - ground
    bright = v[v > 0.5 * contrast]
    if bright.size < 5:
        return False
    plateau = float(np.median(bright))
    return bool(float(bright.max()) - plateau > max(0.12 * plateau, 6.0 * noise))


def _split_failed(
    failed: list[_FailedBlob],
    parts: list[list[Detections]],
    rejected: list[Counter[str]],
    opts: DetectOptions,
) -> None:
    """A second look at failed blobs as wide and as bright as the image's single markers, up to
    three long, and without a glint on them (a spot well above the plateau bends the edge)."""
    refs: dict[int, _SingleMarkers] = {}
    for blob in failed:
        k, r = blob.image, blob.reason
        if k not in refs:  # before any split of image k joins its parts: single markers only
            refs[k] = _SingleMarkers.of(parts[k], opts)
        ref = refs[k]
        major, minor = ref.major_px, ref.minor_px
        split = None
        sized = 0.7 * minor <= blob.axes_px[1] <= 1.4 * major and blob.axes_px[0] <= 3.3 * major
        bright = ref.contrast_lo_dn <= blob.contrast_dn <= ref.contrast_hi_dn
        if sized and bright and blob.contrast_dn >= opts.min_snr * blob.noise_dn:
            if _hot_spot(blob.window, blob.ground_dn, blob.contrast_dn, blob.noise_dn):
                r = "hot_spot"
            else:
                split = split_touching(
                    blob.window,
                    blob.origin,
                    blob.contrast_dn,
                    blob.noise_dn,
                    opts,
                    expected_axes=(major, minor) if ref.known else None,
                )
        if split is None:
            rejected[k][r] += 1
        else:
            parts[k].append(split)


def _assemble(parts: list[Detections], rejected: Counter[str]) -> Detections:
    det, dup = _drop_duplicates(Detections.concatenate(parts))
    if dup:
        rejected["duplicate"] += dup
    return replace(det, rejected={k: v for k, v in rejected.items() if v})


def _drop_duplicates(det: Detections) -> tuple[Detections, int]:
    """Keep one of detections closer than half a diameter (a blob seen as two candidates)."""
    n = len(det)
    if n < 2:
        return det, 0
    d = np.hypot(*(det.centres[:, None, :] - det.centres[None, :, :]).transpose(2, 0, 1))
    close = d < 0.5 * np.maximum(det.axes[:, None, 1], det.axes[None, :, 1])
    np.fill_diagonal(close, False)
    if not close.any():
        return det, 0
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        if keep[i]:
            others = np.flatnonzero(close[i] & keep)
            others = others[others > i]
            keep[others] = False
    return det.take(np.flatnonzero(keep)), int(n - keep.sum())


__all__ = [
    "WINDOW_SIZES",
    "Candidates",
    "DetectOptions",
    "Detections",
    "Image",
    "detect_markers",
    "detect_markers_many",
    "find_candidates",
]
