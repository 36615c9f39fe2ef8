"""The truth tables of a synthetic campaign, ``OUT/truth/`` (docs/synth-truth.md).

Written in a fixed order with fixed number formats, so a campaign's truth is the same
bytes for the same seed.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flapscope.formats import write_json
from flapscope.synth.flap import effective_collective
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.rotor_truth import rotor_truth
from flapscope.synth.truth import CalibrationTruth, FrameTruth

TRUTH_FORMAT = "flapscope.synth-truth/1"
ROTOR_TRUTH_FORMAT = "flapscope.synth-rotor-truth/1"

MARKER_COLUMNS = (
    "revolution,azimuth_index,azimuth_deg,blade_azimuth_deg,lag_deg,pitch_deg,marker_id,radius_mm,"
    "x_rig_mm,y_rig_mm,z_rig_mm,x_hub_mm,y_hub_mm,z_hub_mm,nx_rig,ny_rig,nz_rig,"
    "u_left,v_left,u_right,v_right,cu_left,cv_left,cu_right,cv_right,"
    "visible_left,visible_right,underexposed,flap_mm"
)
FLAP_COLUMNS = (
    "session,azimuth_index,azimuth_deg,marker_id,radius_mm,flap_model_mm,n_frames,"
    "flap_frames_mean_mm,reference_frames_mean_mm,flap_expected_mm"
)
FLAP_BLADES_COLUMNS = FLAP_COLUMNS + ",blade,blade_azimuth_deg"
TRACK_COLUMNS = (
    "session,azimuth_index,azimuth_deg,blade,station_r_mm,flap_model_mm,track_model_mm,lag_model_deg,"
    "flap_expected_mm,track_expected_mm,lag_expected_deg,interpolated"
)
CAL_COLUMNS = (
    "pair,point,x_target_mm,y_target_mm,x_rig_mm,y_rig_mm,z_rig_mm,"
    "u_left,v_left,u_right,v_right,cu_left,cv_left,cu_right,cv_right"
)


def _f(v: float, digits: int = 6) -> str:
    s = f"{float(v):.{digits}f}"
    return "0." + "0" * digits if s == "-0." + "0" * digits else s


def _matrix(m: Any) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(m)]


def _write_lines(path: Path, header: str, rows: Iterable[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write(header + "\n")
        for row in rows:
            fh.write(row + "\n")


def _marker_rows(t: FrameTruth) -> Iterable[str]:
    for j, mid in enumerate(t.marker_ids):
        c, h, n = t.centre_rig_mm[j], t.centre_hub_mm[j], t.normal_rig[j]
        # A rig with several marked blades: each row its own blade's azimuth, lag and pitch.
        angles = (
            (t.blade_azimuth_deg, t.lag_deg, t.pitch_deg)
            if t.blade_angles_deg is None
            else t.blade_angles_deg[j]
        )
        yield ",".join(
            [
                str(t.revolution),
                str(t.azimuth_index),
                _f(t.azimuth_deg),
                *(_f(v) for v in angles),
                str(int(mid)),
                _f(t.radius_mm[j], 3),
                *(_f(v) for v in c),
                *(_f(v) for v in h),
                *(_f(v, 9) for v in n),
                *(_f(v) for v in t.uv_left[j]),
                *(_f(v) for v in t.uv_right[j]),
                *(_f(v) for v in t.centroid_left[j]),
                *(_f(v) for v in t.centroid_right[j]),
                str(int(t.visible_left[j])),
                str(int(t.visible_right[j])),
                str(int(t.underexposed[j])),
                _f(t.flap_mm[j]),
            ]
        )


def write_truth(
    folder: Path,
    rig: SyntheticRig,
    *,
    revolutions: int,
    frames: Sequence[FrameTruth],
    dropped: dict[str, list[tuple[int, int]]],
    calibration: Sequence[CalibrationTruth],
) -> None:
    """Write rig.json, markers/<label>.csv, flap.csv, flap_blades.csv, track.csv, rotor.json,
    glints.csv, calibration_points.csv."""
    folder.mkdir(parents=True, exist_ok=True)
    radii = {int(i): float(r) for lay in rig.layouts for i, r in zip(lay.ids, lay.radii_mm, strict=True)}
    by_session: dict[str, list[FrameTruth]] = defaultdict(list)
    for t in frames:
        by_session[t.label].append(t)
    for state in rig.states:
        rows = (r for t in by_session[state.label] for r in _marker_rows(t))
        _write_lines(folder / "markers" / f"{state.label}.csv", MARKER_COLUMNS, rows)

    # Mean per-frame flap by (session, azimuth, marker): what averaging over revolutions gives.
    n_az = rig.rotor.azimuths_per_rev
    all_ids = rig.all_marker_ids
    col = {int(mid): k for k, mid in enumerate(all_ids)}
    m = len(all_ids)
    means: dict[str, tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]] = {}
    for state in rig.states:
        total = np.zeros((n_az, m))
        count = np.zeros(n_az)
        for t in by_session[state.label]:
            idx = [col[int(i)] for i in t.marker_ids]
            total[t.azimuth_index, idx] += t.flap_mm
            count[t.azimuth_index] += 1
        means[state.label] = (total / np.maximum(count, 1)[:, None], count)
    ref_mean = means[rig.reference.label][0] if rig.reference.label in means else np.zeros((n_az, m))
    flap_rows = []
    blade_rows = []
    for state in rig.states:
        mean, count = means[state.label]
        for az in range(n_az):
            model = rig.true_flap_mm(state, az, all_ids)
            for mid in all_ids:
                j = col[int(mid)]
                blade = rig.blade_of(int(mid))
                row = ",".join(
                    [
                        state.label,
                        str(az),
                        _f(rig.rotor.azimuth_deg(az)),
                        str(int(mid)),
                        _f(radii[int(mid)], 3),
                        _f(model[j]),
                        str(int(count[az])),
                        _f(mean[az, j]),
                        _f(ref_mean[az, j]),
                        _f(mean[az, j] - ref_mean[az, j]),
                    ]
                )
                if blade == 0:
                    flap_rows.append(row)
                blade_rows.append(f"{row},{blade},{_f(rig.blade_azimuth_deg(az, blade))}")
    _write_lines(folder / "flap.csv", FLAP_COLUMNS, flap_rows)
    _write_lines(folder / "flap_blades.csv", FLAP_BLADES_COLUMNS, blade_rows)
    _write_rotor(folder, rig, by_session)

    glint_rows = []
    for t in frames:
        for side, pts in (("left", t.glints_left), ("right", t.glints_right)):
            for p in pts:
                glint_rows.append(f"{t.label},{t.revolution},{t.azimuth_index},{side},{_f(p[0])},{_f(p[1])}")
    _write_lines(folder / "glints.csv", "session,revolution,azimuth_index,camera,x,y", glint_rows)

    cal_rows = []
    for c in calibration:
        for k in range(len(c.object_points)):
            cal_rows.append(
                ",".join(
                    [
                        str(c.index),
                        str(k),
                        _f(c.object_points[k, 0]),
                        _f(c.object_points[k, 1]),
                        *(_f(v) for v in c.points_rig[k]),
                        *(_f(v) for v in c.uv_left[k]),
                        *(_f(v) for v in c.uv_right[k]),
                        *(_f(v) for v in c.centroid_left[k]),
                        *(_f(v) for v in c.centroid_right[k]),
                    ]
                )
            )
    _write_lines(folder / "calibration_points.csv", CAL_COLUMNS, cal_rows)

    geo = rig.geometry
    r_h, t_h = rig.hub_to_rig
    states = []
    for state in rig.states:
        states.append(
            {
                **dataclasses.asdict(state),
                "effective_collective_deg": effective_collective(rig.flap, state)
                if state.role == "measurement"
                else 0.0,
                "markers_file": f"markers/{state.label}.csv",
                "frames": len(by_session[state.label]),
                "dropped": [list(d) for d in dropped.get(state.label, [])],
            }
        )
    doc = {
        "format": TRUTH_FORMAT,
        "campaign": rig.name,
        "seed": rig.seed,
        "revolutions": revolutions,
        "hub_to_rig": {"R": _matrix(r_h), "t_mm": [float(v) for v in t_h]},
        "cameras": {
            side: {"R_base": _matrix(pose[0]), "centre_base_mm": [float(v) for v in pose[1]]}
            for side, pose in (("left", geo.base_to_left), ("right", geo.base_to_right))
        },
        "hub_to_base": {"R": _matrix(geo.hub_to_base[0]), "t_mm": [float(v) for v in geo.hub_to_base[1]]},
        "markers": _markers_doc(rig),
        "states": states,
        "calibration_poses": [
            {
                "index": c.index,
                "left": f"calib/left_{c.index:02d}.png",
                "right": f"calib/right_{c.index:02d}.png",
                "R": _matrix(c.rotation),
                "t_mm": [float(v) for v in c.translation],
                "visible": c.visible,
            }
            for c in calibration
        ],
        "config": {
            "rig": dataclasses.asdict(rig.rig),
            "rotor": dataclasses.asdict(rig.rotor),
            "flap": dataclasses.asdict(rig.flap),
            "options": dataclasses.asdict(rig.options),
            # Only a rig with several marked blades says so (a one-blade rig's rig.json is as it was).
            **({"blades": dataclasses.asdict(rig.blades)} if rig.several else {}),
        },
    }
    write_json(folder / "rig.json", doc)


def _markers_doc(rig: SyntheticRig) -> list[dict[str, Any]]:
    """rig.json's markers: id, radius, arc from the hinge (and, with several marked blades,
    each one's blade and whether it is the guide)."""
    out = []
    for lay in rig.layouts:
        for i, r in zip(lay.ids, lay.radii_mm, strict=True):
            row: dict[str, Any] = {
                "id": int(i),
                "radius_mm": float(r),
                "arc_from_hinge_mm": float(r - rig.rotor.hinge_offset_mm),
            }
            if rig.several:
                row["blade"] = lay.blade
                row["guide"] = int(i) == lay.guide_id
            out.append(row)
    return sorted(out, key=lambda row: int(row["id"]))


def _opt(v: float | None, digits: int = 6) -> str:
    return "" if v is None else _f(v, digits)


def _write_rotor(folder: Path, rig: SyntheticRig, by_session: dict[str, list[FrameTruth]]) -> None:
    """track.csv and rotor.json: the blade comparisons at 0.95 R (flapscope.synth.rotor_truth)."""
    rendered = {label: {(t.revolution, t.azimuth_index) for t in ts} for label, ts in by_session.items()}
    rows, doc = rotor_truth(rig, rendered)
    lines = (
        ",".join(
            [
                r["session"],
                str(r["azimuth_index"]),
                _f(r["azimuth_deg"]),
                str(r["blade"]),
                _f(r["station_r_mm"], 3),
                _f(r["flap_model_mm"]),
                _f(r["track_model_mm"]),
                _f(r["lag_model_deg"]),
                _opt(r["flap_expected_mm"]),
                _opt(r["track_expected_mm"]),
                _opt(r["lag_expected_deg"]),
                str(int(r["interpolated"])),
            ]
        )
        for r in rows
    )
    _write_lines(folder / "track.csv", TRACK_COLUMNS, lines)
    write_json(folder / "rotor.json", {"format": ROTOR_TRUTH_FORMAT, **_rounded(doc)})


def _rounded(x: Any) -> Any:
    """``x`` with every float rounded to 9 digits (fixed bytes across platforms)."""
    if isinstance(x, float):
        return round(x, 9)
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v) for v in x]
    return x
