"""Several marked blades of the synthetic rotor: their marker layouts and their own flap.

With one marked blade (the paper's rig) the rig renders exactly as it always has: blade 0
carries the markers and the other blades follow its shape. With several
(:class:`~flapscope.synth.config.BladesConfig`), blade b sits at psi + b * 360 / B in the
direction of rotation and flaps by the model at its own azimuth, with its own pitch, lag and
bending offsets (:class:`~flapscope.synth.config.BladeOffsets`) and its own revolution
scatter; the trigger's jitter moves the whole rotor. Blade b's markers have the layout's
radii and ids ``b * K + 1 .. (b + 1) * K`` (K the layout's count: the pitch-axis line, then
RotorConfig.chord_markers, at their chord offsets, on every marked blade); blade 0's guide
marker, one pitch inboard of its first marker on the pitch axis, has the id after all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from flapscope.synth.config import BladeOffsets, BladesConfig, FlapConfig, RotorConfig, State
from flapscope.synth.flap import BladeShape, RevolutionScatter, ShapeBasis, blade_shape

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MarkedBlade:
    """One marked blade's markers, in id order: ids (K,), nominal radii (K,) mm, arcs from the
    hinge (K,) mm, chord offsets from the pitch axis (K,) mm (positive towards the leading
    edge; campaign.json markers[].chord_mm), and its guide marker's id (None without one)."""

    blade: int
    ids: NDArray[np.int64]
    radii_mm: F64
    arcs_mm: F64
    chord_mm: F64
    guide_id: int | None = None


def marked_blades(rotor: RotorConfig, blades: BladesConfig) -> tuple[MarkedBlade, ...]:
    """The marked blades' layouts (see the module docstring); ValueError for a layout that
    cannot be (more marked blades than blades, no room for the guide inboard)."""
    if not 1 <= blades.marked <= rotor.blade_count:
        raise ValueError(
            f"marked blades must be 1..{rotor.blade_count} (the rotor's blades), not {blades.marked}"
        )
    layout_radii, layout_chords = rotor.marker_layout_mm()
    radii = np.array(layout_radii, dtype=np.float64)
    chords = np.array(layout_chords, dtype=np.float64)
    count = radii.size
    out = []
    for b in range(blades.marked):
        ids = np.arange(b * count + 1, (b + 1) * count + 1, dtype=np.int64)
        r = radii.copy()
        c = chords.copy()
        guide = None
        if b == 0 and blades.has_guide():
            g_r = rotor.first_marker_radius_mm - rotor.marker_pitch_mm
            if g_r < rotor.root_radius_mm + 0.6 * rotor.marker_diameter_mm:
                raise ValueError(
                    f"no room for a guide marker inboard of the first marker ({rotor.first_marker_radius_mm:g} "
                    f"mm): one pitch in is {g_r:g} mm, at the blade root ({rotor.root_radius_mm:g} mm)"
                )
            guide = blades.marked * count + 1
            ids = np.append(ids, guide)
            r = np.append(r, g_r)
            c = np.append(c, 0.0)
        out.append(MarkedBlade(b, ids, r, r - rotor.hinge_offset_mm, c, guide))
    return tuple(out)


def offset_state(state: State, offsets: BladeOffsets) -> State:
    """The state blade of ``offsets`` flies in: its collective moved by its pitch offset
    (measurement states only; the label stays the session's)."""
    if state.role == "reference" or offsets.pitch_deg == 0.0:
        return state
    return replace(state, collective_deg=state.collective_deg + offsets.pitch_deg)


def own_shape(
    flap: FlapConfig,
    rotor: RotorConfig,
    state: State,
    psi_deg: float,
    scatter: RevolutionScatter | None,
    offsets: BladeOffsets,
) -> BladeShape:
    """A blade's shape at its own azimuth ``psi_deg`` with its offsets (``scatter`` None: the model)."""
    shape = blade_shape(flap, rotor, offset_state(state, offsets), psi_deg, scatter)
    if state.role == "reference":
        return shape
    return replace(
        shape, elastic_mm=shape.elastic_mm * offsets.bending_scale, lag_deg=shape.lag_deg + offsets.lag_deg
    )


def station_arc_mm(rotor: RotorConfig, basis: ShapeBasis, shape: BladeShape, r_mm: float) -> float:
    """The arc length s (mm from the hinge) of ``shape``'s quarter-chord point at distance
    ``r_mm`` from the shaft axis (the blade lags about the hinge and shortens in plane as it
    flaps), by Newton's method on the in-plane distance."""
    e = rotor.hinge_offset_mm
    zeta = math.radians(shape.lag_deg)
    # |e radial + x radial_lagged| = r, the lagged direction zeta off the radial one.
    x = -e * math.cos(zeta) + math.sqrt(max(r_mm * r_mm - (e * math.sin(zeta)) ** 2, 0.0))
    s = x
    for _ in range(8):
        arr = np.array([s])
        step = (x - float(basis.inplane(shape, arr)[0])) / math.sqrt(
            max(1.0 - float(basis.slope(shape, arr)[0]) ** 2, 1e-12)
        )
        s += step
        if abs(step) < 1e-10:
            break
    return s


def deflection_at(basis: ShapeBasis, shape: BladeShape, s_mm: float) -> float:
    """w(s) (mm along hub Z) of ``shape`` at arc length ``s_mm``."""
    return float(basis.deflection(shape, np.array([s_mm]))[0])
