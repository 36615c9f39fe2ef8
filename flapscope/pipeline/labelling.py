"""Stage 2, first step: stage-1 frames labelled with marker ids by radius from the shaft axis.

Labelling needs a shaft axis (first from the blade lines, then the hub frame's); the
centres' perspective bias is corrected against the same axis before labelling.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.formats import Campaign
from flapscope.pipeline.blade_labels import BladeNamer, BladeNaming
from flapscope.pipeline.errors import ProcessingError
from flapscope.pipeline.frames import FramePoints
from flapscope.rotor.hub import rotation_sign
from flapscope.rotor.points import PointTable
from flapscope.vision.calibration_uncertainty import CalibrationBasis, point_sensitivity
from flapscope.vision.ids import assign_ids
from flapscope.vision.measure import FrameMeasurement, StereoRig, refine_many_with_bias

Array = np.ndarray[Any, np.dtype[np.float64]]


@dataclass(frozen=True)
class Labelled:
    """Stage-1 frames turned into a labelled point table, and what could not be labelled."""

    points: PointTable
    residual_px: Array
    unproven: dict[str, int]
    frames_without_ids: int
    # (K, 3, 3) mm^2, rig frame: each point's covariance from the calibration's (systematic),
    # None when the calibration has no covariance or a frame was measured without it.
    cov_calib_mm2: Array | None = None
    # (K, 3, P') mm, rig frame: how each point moves for a one-sigma move of the calibration
    # along each of its basis's directions (type B, flapscope.uncertainty); None without a
    # covariance or a rig. calib_name: that basis's name (the type B part's identity).
    jac_calib: Array | None = None
    calib_name: str | None = None
    # Several marked blades: how the blade lines were named (None for one marked blade).
    naming: BladeNaming | None = None


def blade_markers(campaign: Campaign) -> tuple[int, list[int], float]:
    """The measured blade (the lowest-numbered marked one), its marker ids and marker diameter."""
    blade = min(m.blade for m in campaign.markers)
    specs = [m for m in campaign.markers if m.blade == blade]
    return blade, [m.id for m in specs], float(np.mean([m.diameter_mm for m in specs]))


def label_frames(
    frames: Sequence[FramePoints],
    campaign: Campaign,
    axis_point: Array,
    axis_dir: Array,
    *,
    bias: bool,
    rig: StereoRig | None,
    axis_is_up: bool = False,
    x_axis: Array | None = None,
) -> Labelled:
    """The frames' points labelled against the axis (point, direction in the rig frame).

    ``bias`` (with ``rig``): correct the centres' perspective bias first. ``axis_is_up``: the
    axis points to hub +Z (the hub frame's), so that with the campaign's rotation it says on
    which side of the blade its leading edge is (a layout with markers across the chord).
    With ``rig`` and a calibration covariance, each point's calibration sensitivity is kept
    (``jac_calib``, from the centres it was triangulated from; one marked blade only). With
    several marked blades each frame's blade lines are named first
    (:mod:`flapscope.pipeline.blade_labels`; ``x_axis``: the hub frame's X, when there is
    one). Raises ProcessingError when no frame has a marker whose radius matches the layout.
    """
    sign = rotation_sign(campaign.rotor.rotation) if axis_is_up else None
    if len(campaign.marked_blades) > 1:
        return _label_blades(
            frames, campaign, axis_point, axis_dir, bias=bias, rig=rig, x_axis=x_axis, chord_sign=sign
        )
    blade, ids_of_blade, diameter = blade_markers(campaign)
    basis = CalibrationBasis.of(rig.calibration) if rig is not None else None
    jac: list[Array] = []
    valid_ids = set(ids_of_blade)
    rev: list[int] = []
    az: list[int] = []
    mid: list[int] = []
    xyz: list[Array] = []
    cov: list[Array] = []
    res: list[Array] = []
    cal: list[Array | None] = []
    unproven: Counter[str] = Counter()
    empty = 0
    for fp, m in zip(frames, _refined(frames, axis_dir, diameter, bias=bias, rig=rig), strict=True):
        try:
            a = assign_ids(m.xyz_rig_mm, axis_point, axis_dir, campaign.markers, blade=blade, chord_sign=sign)
        except ValueError:
            unproven["too_many_points"] += len(m)
            empty += 1
            continue
        for k, v in a.unproven.items():
            unproven[k] += v
        keep = a.proven_mask & np.array([int(i) in valid_ids for i in a.ids], dtype=bool)
        if not keep.any():
            empty += 1
            continue
        n = int(keep.sum())
        rev.extend([fp.revolution] * n)
        az.extend([fp.azimuth_index] * n)
        mid.extend(int(i) for i in a.ids[keep])
        xyz.append(m.xyz_rig_mm[keep])
        cov.append(m.cov_mm2[keep])
        res.append(m.residual_px[keep])
        cal.append(None if m.cov_calib_mm2 is None else m.cov_calib_mm2[keep])
        if basis is not None and rig is not None:
            jac.append(
                point_sensitivity(
                    m.uv_left[keep],
                    m.uv_right[keep],
                    rig.calibration,
                    basis,
                    xyz=m.xyz_rig_mm[keep],
                    sigma_px=m.sigma_px[keep],
                )
            )
    return _labelled(
        rev,
        az,
        mid,
        xyz,
        cov,
        res,
        cal,
        unproven,
        empty,
        jac=jac if basis is not None else None,
        calib_name=None if basis is None else basis.name,
    )


def _refined(
    frames: Sequence[FramePoints], axis_dir: Array, diameter: float, *, bias: bool, rig: StereoRig | None
) -> list[FrameMeasurement]:
    """The frames' measurements, their centres' perspective bias corrected (``bias`` with a
    rig) against the axis as the markers' normal: all frames in one batch."""
    measured = [fp.measurement for fp in frames]
    if not bias or rig is None:
        return measured
    return refine_many_with_bias(measured, axis_dir, diameter, rig)


def _labelled(
    rev: list[int],
    az: list[int],
    mid: list[int],
    xyz: list[Array],
    cov: list[Array],
    res: list[Array],
    cal: list[Array | None],
    unproven: Counter[str],
    empty: int,
    naming: BladeNaming | None = None,
    *,
    jac: list[Array] | None = None,
    calib_name: str | None = None,
) -> Labelled:
    if not xyz:
        raise ProcessingError(
            "no frame has a marker whose radius matches the campaign's layout: check campaign.json "
            "markers[].radius_mm and the calibration"
        )
    table = PointTable(
        revolution=np.array(rev),
        azimuth_index=np.array(az),
        marker_id=np.array(mid),
        xyz_mm=np.concatenate(xyz),
        cov_mm2=np.concatenate(cov),
    )
    cov_calib = None if any(c is None for c in cal) else np.concatenate([c for c in cal if c is not None])
    jac_calib = np.concatenate(jac) if jac is not None else None
    return Labelled(
        table,
        np.concatenate(res),
        dict(unproven),
        empty,
        cov_calib,
        jac_calib=jac_calib,
        calib_name=calib_name,
        naming=naming,
    )


def _label_blades(
    frames: Sequence[FramePoints],
    campaign: Campaign,
    axis_point: Array,
    axis_dir: Array,
    *,
    bias: bool,
    rig: StereoRig | None,
    x_axis: Array | None,
    chord_sign: int | None,
) -> Labelled:
    """:func:`label_frames` for several marked blades: blade lines named, then ids per blade."""
    diameter = float(np.mean([m.diameter_mm for m in campaign.markers]))
    measured = _refined(frames, axis_dir, diameter, bias=bias, rig=rig)
    namer = BladeNamer(campaign, axis_point, axis_dir, x_axis=x_axis)
    named, naming = namer.name([(fp.azimuth_index, m) for fp, m in zip(frames, measured, strict=True)])
    ids_of = {b: {m.id for m in campaign.markers if m.blade == b} for b in campaign.marked_blades}
    rev: list[int] = []
    az: list[int] = []
    mid: list[int] = []
    xyz: list[Array] = []
    cov: list[Array] = []
    res: list[Array] = []
    cal: list[Array | None] = []
    unproven: Counter[str] = Counter()
    empty = 0
    for fp, m, blades in zip(frames, measured, named, strict=True):
        kept = 0
        for b, rows in sorted(blades.items()):
            if b not in ids_of:
                unproven["unmarked_blade"] += int(rows.size)
                continue
            try:
                a = assign_ids(
                    m.xyz_rig_mm[rows], axis_point, axis_dir, campaign.markers, blade=b, chord_sign=chord_sign
                )
            except ValueError:
                unproven["too_many_points"] += int(rows.size)
                continue
            for k, v in a.unproven.items():
                unproven[k] += v
            keep = a.proven_mask & np.array([int(i) in ids_of[b] for i in a.ids], dtype=bool)
            if not keep.any():
                continue
            sel = rows[keep]
            n = int(keep.sum())
            kept += n
            rev.extend([fp.revolution] * n)
            az.extend([fp.azimuth_index] * n)
            mid.extend(int(i) for i in a.ids[keep])
            xyz.append(m.xyz_rig_mm[sel])
            cov.append(m.cov_mm2[sel])
            res.append(m.residual_px[sel])
            cal.append(None if m.cov_calib_mm2 is None else m.cov_calib_mm2[sel])
        if not kept:
            empty += 1
    return _labelled(rev, az, mid, xyz, cov, res, cal, unproven, empty, naming)


def axis_markers(campaign: Campaign, blade: int | None = None) -> list[int]:
    """The markers of ``blade`` (default: the measured blade) on its pitch axis (chord 0): the
    blade line of flap modes, lead-lag and the hub frame's origin; all of its markers when
    none is at chord 0."""
    if blade is None:
        blade = blade_markers(campaign)[0]
    ids = [m.id for m in campaign.markers if m.blade == blade]
    on_axis = [m.id for m in campaign.markers if m.blade == blade and m.chord_mm == 0.0]
    return on_axis or ids


def sigma_along(axis: Array, cov: Array | None) -> Array | None:
    """(K,) standard deviations along ``axis`` (3,) of (K, 3, 3) covariances, or None."""
    return None if cov is None else np.sqrt(np.maximum(np.einsum("i,kij,j->k", axis, cov, axis), 0.0))


def frame_counts(frames: Sequence[FramePoints], labelled: Labelled) -> dict[str, Any]:
    """What the frames gave: frames measured and without ids, points, revolutions, rejections by reason."""
    rejected: Counter[str] = Counter()
    for fp in frames:
        for k, v in fp.measurement.rejected.items():
            rejected[k] += v
    for k, v in labelled.unproven.items():
        rejected[f"ids:{k}"] += v
    return {
        "frames_measured": len(frames),
        "frames_without_ids": labelled.frames_without_ids,
        "points": len(labelled.points),
        "revolutions": len(set(int(r) for r in labelled.points.revolution)),
        "rejected": dict(sorted(rejected.items())),
        **({} if labelled.naming is None else {"blade_naming": labelled.naming.to_dict()}),
    }
