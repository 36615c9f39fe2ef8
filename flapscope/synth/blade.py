"""Blade kinematics: where a blade's quarter-chord line and its surface frame are, hub frame.

The blade sweeps about the hub Z axis; its quarter-chord line starts at the flap hinge
(``hinge_offset_mm`` from the shaft), lags about a vertical axis through the hinge,
flaps along Z (:mod:`flapscope.synth.flap`) and feathers about itself by the pitch.
Markers are stickers on the surface that faces the cameras (the lower one for a rig below
the rotor, the upper one for a rig above it) centred on that line or at a chord offset from
it (RotorConfig.chord_markers); a twisting blade (RotorConfig.torsion) pitches each section
by its own angle; the blade is a surface
of no thickness, so a marker's disk lies in the surface's tangent plane either way and
its normal (:meth:`SurfaceFrames.facing`) follows flap slope and pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.synth.config import RotorConfig
from flapscope.synth.flap import BladeShape, ShapeBasis, section_pitch_deg

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SurfaceFrames:
    """Points of a blade's quarter-chord line with their surface frames, all (N, 3), hub frame.

    ``point`` mm; unit vectors ``span`` (outwards along the line), ``chord`` (towards the
    leading edge, in the chord plane) and ``down`` (the lower surface's normal, facing the
    cameras below).
    """

    point: F64
    span: F64
    chord: F64
    down: F64

    def facing(self, viewpoint: str) -> F64:
        """Unit normals (N, 3) of the surface that cameras at ``viewpoint`` see: ``down``
        for "below", the upper surface's (-``down``) for "above"."""
        return self.down if viewpoint == "below" else -self.down


def blade_azimuth_deg(rotor: RotorConfig, shape: BladeShape, blade: int) -> float:
    """Actual azimuth of blade ``blade`` (blade 0 carries the markers), degrees."""
    return shape.azimuth_deg + blade * 360.0 / rotor.blade_count


def surface_frames(
    rotor: RotorConfig, basis: ShapeBasis, shape: BladeShape, s: F64, *, blade: int = 0
) -> SurfaceFrames:
    """The quarter-chord line of ``blade`` at arc lengths ``s`` (N,) mm from the hinge."""
    s = np.asarray(s, dtype=np.float64)
    sign = 1.0 if rotor.rotation == "ccw" else -1.0
    psi = math.radians(blade_azimuth_deg(rotor, shape, blade))
    radial = np.array([math.cos(psi), sign * math.sin(psi), 0.0])
    motion = np.array([-math.sin(psi), sign * math.cos(psi), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    zeta = math.radians(shape.lag_deg)
    radial_l = math.cos(zeta) * radial - math.sin(zeta) * motion
    motion_l = math.sin(zeta) * radial + math.cos(zeta) * motion
    w = basis.deflection(shape, s)[:, None]
    w1 = basis.slope(shape, s)[:, None]
    x = basis.inplane(shape, s)[:, None]
    ct = np.sqrt(1.0 - w1 * w1)
    point = rotor.hinge_offset_mm * radial + x * radial_l + w * up
    span = ct * radial_l + w1 * up
    normal_up = -w1 * radial_l + ct * up
    if rotor.torsion is None:
        phi = math.radians(shape.pitch_deg)
        chord = math.cos(phi) * motion_l + math.sin(phi) * normal_up
        down = -(math.cos(phi) * normal_up - math.sin(phi) * motion_l)
    else:  # each section at its own pitch: built-in and elastic twist
        ph = np.radians(section_pitch_deg(rotor, shape, s))[:, None]
        chord = np.cos(ph) * motion_l + np.sin(ph) * normal_up
        down = -(np.cos(ph) * normal_up - np.sin(ph) * motion_l)
    return SurfaceFrames(point, span, np.broadcast_to(chord, point.shape).copy(), down)


def blade_outline(
    rotor: RotorConfig, basis: ShapeBasis, shape: BladeShape, *, blade: int, samples: int = 48
) -> F64:
    """The lower surface's outline of ``blade``, (2 * samples, 3) mm, hub frame: the leading
    edge from root to tip, then the trailing edge back; a closed polygon."""
    s0 = rotor.root_radius_mm - rotor.hinge_offset_mm
    s = np.linspace(s0, rotor.blade_span_mm, samples)
    f = surface_frames(rotor, basis, shape, s, blade=blade)
    c = rotor.chord_mm
    le = f.point + 0.25 * c * f.chord
    te = f.point - 0.75 * c * f.chord
    return np.vstack([le, te[::-1]])


def grip_outline(
    rotor: RotorConfig, basis: ShapeBasis, shape: BladeShape, *, blade: int, samples: int = 6
) -> F64:
    """The narrower blade grip from the hub to the blade root, as :func:`blade_outline`."""
    s = np.linspace(0.0, rotor.root_radius_mm - rotor.hinge_offset_mm + 5.0, samples)
    f = surface_frames(rotor, basis, shape, s, blade=blade)
    half = 0.3 * rotor.chord_mm
    return np.vstack([f.point + half * f.chord, (f.point - half * f.chord)[::-1]])


def hub_outline(rotor: RotorConfig, *, samples: int = 48, face_z_mm: float = -20.0) -> F64:
    """The hub's face, a disk of ``hub_radius_mm`` at hub Z ``face_z_mm`` (-20: the lower
    face, seen from below; +20 the upper one), (samples, 3) mm, hub frame."""
    a = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    r = rotor.hub_radius_mm
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.full_like(a, face_z_mm)])
