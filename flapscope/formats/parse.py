"""Parse and validate the JSON of each spec file into its typed object.

Each ``parse_*`` takes the decoded JSON object and the file's name (used in messages)
and returns the object, or raises :class:`FormatError` listing every problem found.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from flapscope.formats.fields import Fields
from flapscope.formats.models import (
    CALIBRATION_FORMAT,
    CALIBRATION_IMAGES_FORMAT,
    CAMPAIGN_FORMAT,
    SESSION_FORMAT,
    Approach,
    Calibration,
    CalibrationImages,
    CameraModel,
    Campaign,
    Frame,
    ImagePair,
    MarkerSpec,
    Matrix3,
    ParameterCovariance,
    Role,
    Rotation,
    Rotor,
    Session,
    Target,
    TargetType,
    TrackSettings,
)

DIST_LENGTHS = (4, 5, 8, 12, 14)


def parse_campaign(obj: dict[str, Any], file: str) -> Campaign:
    f = Fields(file)
    f.format_tag(obj, CAMPAIGN_FORMAT)
    name = f.string(obj, "name")
    rotor_obj = f.object(obj, "rotor")
    rotor = None
    if rotor_obj is not None:
        tip = f.number(rotor_obj, "tip_radius_mm", "rotor", exclusive_minimum=0.0)
        hinge = f.number(rotor_obj, "hinge_offset_mm", "rotor", minimum=0.0)
        blades = f.integer(rotor_obj, "blade_count", "rotor", minimum=1)
        rotation = f.string(rotor_obj, "rotation", "rotor", choices=("ccw", "cw"))
        if tip is not None and hinge is not None and hinge >= tip:
            f.problem("rotor.hinge_offset_mm", f"{hinge:g} must be less than tip_radius_mm ({tip:g})")
        if None not in (tip, hinge, blades, rotation):
            rotor = Rotor(
                tip_radius_mm=cast(float, tip),
                hinge_offset_mm=cast(float, hinge),
                blade_count=cast(int, blades),
                rotation=cast(Rotation, rotation),
            )
    markers: list[MarkerSpec] = []
    marker_list = f.array(obj, "markers")
    if marker_list is not None:
        if not marker_list:
            f.problem("markers", "must list at least one marker")
        seen: dict[int, int] = {}
        where_of: dict[int, str] = {}
        chordwise = False
        for i, m in enumerate(marker_list):
            where = f"markers[{i}]"
            if not isinstance(m, dict):
                f.problem(where, "must be an object")
                continue
            mid = f.integer(m, "id", where)
            blade = f.integer(m, "blade", where, minimum=0)
            radius = f.number(m, "radius_mm", where, exclusive_minimum=0.0)
            diameter = f.number(m, "diameter_mm", where, exclusive_minimum=0.0)
            # Optional (docs/formats.md): the chordwise offset from the pitch axis (null: absent).
            before = len(f.issues)
            chord = f.number(m, "chord_mm", where, required=False)
            chord_ok = len(f.issues) == before
            chordwise = chordwise or chord is not None
            if chord is not None and radius is not None and abs(chord) >= radius:
                f.problem(f"{where}.chord_mm", f"{chord:g} is not less than the marker's radius {radius:g}")
            # Optional (docs/formats.md): the marker names its blade.
            guide = f.boolean(m, "guide", where, required=False)
            if mid is not None:
                if mid in seen:
                    f.problem(f"{where}.id", f"{mid} is already the id of markers[{seen[mid]}]")
                seen[mid] = i
            if rotor is not None and blade is not None and blade >= rotor.blade_count:
                f.problem(f"{where}.blade", f"{blade} is not a blade of a {rotor.blade_count}-blade rotor")
            if rotor is not None and radius is not None and radius > rotor.tip_radius_mm:
                f.problem(
                    f"{where}.radius_mm", f"{radius:g} is beyond the tip radius {rotor.tip_radius_mm:g}"
                )
            if None not in (mid, blade, radius, diameter) and chord_ok:
                markers.append(
                    MarkerSpec(
                        cast(int, mid),
                        cast(int, blade),
                        cast(float, radius),
                        cast(float, diameter),
                        chord_mm=0.0 if chord is None else chord,
                        guide=bool(guide),
                    )
                )
                where_of[markers[-1].id] = where
        if chordwise:
            _check_overlaps(f, markers, where_of)
        _check_guides(f, markers)
    azimuths = f.integer(obj, "azimuths_per_rev", minimum=1)
    azimuth0 = f.number(obj, "azimuth0_deg")
    calibration = f.path(obj, "calibration")
    # Optional (an addition to formats.md, docs/formats.md): what the engineer knows of the rig.
    rig_obj = f.object(obj, "rig", required=False)
    distance = None
    if rig_obj is not None:
        distance = f.number(rig_obj, "distance_mm", "rig", required=False, exclusive_minimum=0.0)
    track = _track(f, obj, rotor)
    f.raise_if_any()
    return Campaign(
        name=cast(str, name),
        rotor=cast(Rotor, rotor),
        markers=tuple(markers),
        azimuths_per_rev=cast(int, azimuths),
        azimuth0_deg=cast(float, azimuth0),
        calibration=cast(str, calibration),
        rig_distance_mm=distance,
        track=track,
    )


#: How near (mm) another marked blade's marker may come to a guide's radius: the id tolerance.
GUIDE_CLEARANCE_MM = 20.0


def _check_guides(f: Fields, markers: list[MarkerSpec]) -> None:
    """A guide names its blade: one a blade, at a radius no other marked blade has a marker near."""
    guides = [(i, m) for i, m in enumerate(markers) if m.guide]
    seen: dict[int, int] = {}
    for i, g in guides:
        if g.blade in seen:
            f.problem(
                f"markers[{i}].guide", f"blade {g.blade} already has a guide marker (id {seen[g.blade]})"
            )
            continue
        seen[g.blade] = g.id
        for m in markers:
            if m.blade != g.blade and abs(m.radius_mm - g.radius_mm) < GUIDE_CLEARANCE_MM:
                f.problem(
                    f"markers[{i}].radius_mm",
                    f"the guide marker's radius {g.radius_mm:g} is within {GUIDE_CLEARANCE_MM:g} mm of marker "
                    f"{m.id} of blade {m.blade} ({m.radius_mm:g}): it could not tell its blade from that one",
                )


def _track(f: Fields, obj: dict[str, Any], rotor: Rotor | None) -> TrackSettings | None:
    """campaign.json ``track`` (optional, docs/formats.md)."""
    t = f.object(obj, "track", required=False)
    if t is None:
        return None
    station = f.number(t, "station_r_over_R", "track", required=False, exclusive_minimum=0.0, maximum=1.0)
    ref = t.get("reference_blade")
    blade = None if ref is None else f.integer(t, "reference_blade", "track", minimum=0)
    if blade is not None and rotor is not None and blade >= rotor.blade_count:
        f.problem("track.reference_blade", f"{blade} is not a blade of a {rotor.blade_count}-blade rotor")
    tol = f.number(t, "tolerance_mm", "track", required=False, exclusive_minimum=0.0)
    if station is not None and rotor is not None and station * rotor.tip_radius_mm <= rotor.hinge_offset_mm:
        f.problem("track.station_r_over_R", f"{station:g} R is inside the flap hinge")
    return TrackSettings(
        station_r_over_R=0.95 if station is None else station, reference_blade=blade, tolerance_mm=tol
    )


def _check_overlaps(f: Fields, markers: list[MarkerSpec], where_of: dict[int, str]) -> None:
    """A problem for each two markers of one blade whose disks overlap on the layout drawing
    (centres closer than their mean diameter), once the layout places markers by chord: two
    lines of markers must stay apart to be told apart in the images."""
    if not markers:
        return
    reach = max(m.diameter_mm for m in markers)
    ordered = sorted(markers, key=lambda m: (m.blade, m.radius_mm))
    for i, a in enumerate(ordered):
        # A sweep along the radius: only markers within one diameter of radius can overlap.
        for b in ordered[i + 1 :]:
            if b.blade != a.blade or b.radius_mm - a.radius_mm >= reach:
                break
            gap = float(np.hypot(a.radius_mm - b.radius_mm, a.chord_mm - b.chord_mm))
            if gap < 0.5 * (a.diameter_mm + b.diameter_mm):
                f.problem(
                    where_of[b.id],
                    f"marker {b.id} overlaps marker {a.id} ({where_of[a.id]}): their centres are "
                    f"{gap:.1f} mm apart (radius_mm, chord_mm), less than their diameter",
                )


def _image_size(f: Fields, obj: dict[str, Any]) -> tuple[int, int] | None:
    value = obj.get("image_size")
    if "image_size" not in obj:
        f.problem("image_size", "is required but missing")
        return None
    ok = (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    )
    if not ok or not isinstance(value, list):
        f.problem("image_size", f"must be [width, height] in whole pixels, not {value!r}")
        return None
    return (int(value[0]), int(value[1]))


def _camera(f: Fields, obj: dict[str, Any], key: str) -> CameraModel | None:
    cam = f.object(obj, key)
    if cam is None:
        return None
    K = f.matrix(cam, "K", key, 3, 3)
    dist = f.vector(cam, "dist", key, DIST_LENGTHS)
    if K is not None:
        k = np.array(K)
        if not (
            k[0, 0] > 0 and k[1, 1] > 0 and k[2, 2] == 1.0 and k[1, 0] == 0 and k[2, 0] == 0 and k[2, 1] == 0
        ):
            f.problem(f"{key}.K", "must be an upper-triangular camera matrix with fx, fy > 0 and K[2][2] = 1")
            return None
    if K is None or dist is None:
        return None
    return CameraModel(K=cast(Matrix3, K), dist=dist)


def parse_calibration(obj: dict[str, Any], file: str) -> Calibration:
    f = Fields(file)
    f.format_tag(obj, CALIBRATION_FORMAT)
    size = _image_size(f, obj)
    left = _camera(f, obj, "left")
    right = _camera(f, obj, "right")
    R = f.matrix(obj, "R", "", 3, 3)
    if R is not None:
        r = np.array(R)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            f.problem("R", "must be a rotation matrix (orthonormal, determinant +1)")
    T = f.vector(obj, "T", "", (3,))
    if T is not None and np.linalg.norm(T) == 0:
        f.problem("T", "must not be zero: the two cameras cannot be at the same place")
    rms = f.number(obj, "rms_px", required=False, minimum=0.0)
    covariance = _covariance(f, obj) if "covariance" in obj else None
    std = _std(f, obj, covariance) if "std" in obj else None
    f.raise_if_any()
    return Calibration(
        image_size=cast(tuple[int, int], size),
        left=cast(CameraModel, left),
        right=cast(CameraModel, right),
        R=cast(Matrix3, R),
        T=cast(tuple[float, float, float], T),
        rms_px=rms,
        covariance=covariance,
        std=std,
    )


def _covariance(f: Fields, obj: dict[str, Any]) -> ParameterCovariance | None:
    """The optional ``covariance``: unique parameter names and a symmetric positive
    semi-definite matrix over them (docs/calibration.md)."""
    cov = f.object(obj, "covariance")
    if cov is None:
        return None
    names = f.array(cov, "parameters", "covariance")
    if names is None:
        return None
    if not names or not all(isinstance(n, str) and n for n in names):
        f.problem("covariance.parameters", "must be a non-empty array of parameter names (strings)")
        return None
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        f.problem("covariance.parameters", f"names a parameter more than once: {', '.join(repeated)}")
        return None
    m = f.matrix(cov, "matrix", "covariance", len(names), len(names))
    if m is None:
        return None
    a = np.array(m, dtype=np.float64)
    d = np.diag(a)
    scale = np.sqrt(np.maximum(np.outer(d, d), 0.0))
    if np.any(d < 0) or not np.all(np.abs(a - a.T) <= 1e-9 * scale + 1e-300):
        f.problem("covariance.matrix", "must be symmetric with a non-negative diagonal")
        return None
    # Positive semi-definite, judged on the correlation matrix so that units do not matter.
    inv = np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 0.0)
    if np.linalg.eigvalsh(a * np.outer(inv, inv)).min() < -1e-6:
        f.problem("covariance.matrix", "is not positive semi-definite (not a covariance)")
        return None
    return ParameterCovariance(tuple(names), m)


def _std(
    f: Fields, obj: dict[str, Any], covariance: ParameterCovariance | None
) -> tuple[tuple[str, float], ...] | None:
    """The optional ``std``: parameter name -> standard deviation (>= 0), agreeing with the
    covariance's diagonal where both name a parameter."""
    value = obj.get("std")
    if not isinstance(value, dict) or not value:
        f.problem("std", "must be a non-empty object of parameter name -> standard deviation")
        return None
    out: list[tuple[str, float]] = []
    diag = covariance.std() if covariance is not None else {}
    for name, v in value.items():
        x = f.check_number(v, f"std.{name}", minimum=0.0)
        if x is None:
            continue
        if name in diag and abs(x - diag[name]) > 1e-6 * max(x, diag[name]):
            f.problem(f"std.{name}", f"{x:g} is not the square root of its covariance ({diag[name]:g})")
            continue
        out.append((str(name), x))
    return tuple(out)


def parse_calibration_images(obj: dict[str, Any], file: str) -> CalibrationImages:
    f = Fields(file)
    f.format_tag(obj, CALIBRATION_IMAGES_FORMAT)
    size = _image_size(f, obj)
    target = None
    t = f.object(obj, "target")
    if t is not None:
        ttype = f.string(t, "type", "target", choices=("chessboard", "circles", "acircles"))
        cols = f.integer(t, "columns", "target", minimum=2)
        rows = f.integer(t, "rows", "target", minimum=2)
        pitch = f.number(t, "pitch_mm", "target", exclusive_minimum=0.0)
        if None not in (ttype, cols, rows, pitch):
            target = Target(cast(TargetType, ttype), cast(int, cols), cast(int, rows), cast(float, pitch))
    pairs: list[ImagePair] = []
    plist = f.array(obj, "pairs")
    if plist is not None:
        if not plist:
            f.problem("pairs", "must list at least one image pair")
        for i, p in enumerate(plist):
            where = f"pairs[{i}]"
            if not isinstance(p, dict):
                f.problem(where, "must be an object")
                continue
            left = f.path(p, "left", where)
            right = f.path(p, "right", where)
            if left is not None and right is not None:
                pairs.append(ImagePair(left, right))
    f.raise_if_any()
    return CalibrationImages(
        image_size=cast(tuple[int, int], size), target=cast(Target, target), pairs=tuple(pairs)
    )


def parse_session(obj: dict[str, Any], file: str) -> Session:
    f = Fields(file)
    f.format_tag(obj, SESSION_FORMAT)
    campaign = f.string(obj, "campaign")
    label = f.string(obj, "label")
    if label is not None and (not label or "/" in label or "\\" in label or label in (".", "..")):
        f.problem("label", f"{label!r} must be a non-empty name without '/' or '\\'")
    role = f.string(obj, "role", choices=("reference", "measurement"))
    speed = f.number(obj, "rotor_speed_rpm", exclusive_minimum=0.0)
    collective = f.number(obj, "collective_deg")
    approach = f.string(obj, "collective_approach", required=False, choices=("up", "down"))
    cyclic = f.number(obj, "cyclic_deg")
    azimuths = f.integer(obj, "azimuths_per_rev", minimum=1)
    frames: list[Frame] = []
    flist = f.array(obj, "frames")
    if flist is not None:
        seen: dict[tuple[int, int], int] = {}
        for i, fr in enumerate(flist):
            where = f"frames[{i}]"
            if not isinstance(fr, dict):
                f.problem(where, "must be an object")
                continue
            rev = f.integer(fr, "revolution", where, minimum=0)
            az = f.integer(fr, "azimuth_index", where, minimum=0)
            left = f.path(fr, "left", where)
            right = f.path(fr, "right", where)
            t = f.number(fr, "time_s", where, required=False)
            if az is not None and azimuths is not None and az >= azimuths:
                f.problem(f"{where}.azimuth_index", f"{az} is not below azimuths_per_rev ({azimuths})")
            if rev is not None and az is not None:
                key = (rev, az)
                if key in seen:
                    f.problem(
                        where,
                        f"revolution {rev}, azimuth_index {az} is already frames[{seen[key]}]",
                    )
                else:
                    seen[key] = i
            if None not in (rev, az, left, right):
                frames.append(Frame(cast(int, rev), cast(int, az), cast(str, left), cast(str, right), t))
    f.raise_if_any()
    return Session(
        campaign=cast(str, campaign),
        label=cast(str, label),
        role=cast(Role, role),
        rotor_speed_rpm=cast(float, speed),
        collective_deg=cast(float, collective),
        cyclic_deg=cast(float, cyclic),
        azimuths_per_rev=cast(int, azimuths),
        frames=tuple(frames),
        collective_approach=cast(Approach | None, approach),
    )
