"""Hub-frame points of a blade with known flap, lag, pitch and elastic twist, for torsion tests.

The blade surface is S(r, c) = L(r) + c C(r): L(r) the pitch axis at radius r, flapped along Z
by z(r) = a (r - e) + b (r - e)^2 (zero at the hinge e) and lagged by zeta about a vertical
axis through the hinge; C(r) the unit chord direction at section pitch phi(r) about the span
tangent: C = cos(phi) m + sin(phi) n, m horizontal towards the leading edge, n the up normal
perpendicular to the span. Written from the geometry, independently of flapscope's formulas.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import MarkerSpec
from flapscope.rotor.points import PointTable

F64 = NDArray[np.float64]
E = 150.0  # hinge offset
R = 2100.0  # tip radius
M = 18  # azimuths a revolution


@dataclass(frozen=True)
class BladeState:
    """One frame's blade: flap coefficients a (rad) and b (1/mm), lag zeta (deg, behind), and
    the section pitch phi(r) (deg) as a function of radius."""

    a: float
    b: float
    lag_deg: float
    pitch_deg: Callable[[F64], F64]


def layout(radii: Sequence[float], *, fore: float = 0.0, aft: float = -65.0, aft_dr: float = 0.0,
           axis_radii: Sequence[float] = ()) -> list[MarkerSpec]:  # fmt: skip
    """Stations at ``radii``: a marker at chord ``fore`` and one at ``aft`` (``aft_dr`` further out),
    ids 1, 2 at the first station, 3, 4 at the next ...; then single markers at chord 0 at
    ``axis_radii``."""
    out = []
    for j, r in enumerate(radii):
        out.append(MarkerSpec(2 * j + 1, 0, float(r), 44.0, chord_mm=fore))
        out.append(MarkerSpec(2 * j + 2, 0, float(r) + aft_dr, 44.0, chord_mm=aft))
    for k, r in enumerate(axis_radii):
        out.append(MarkerSpec(100 + k, 0, float(r), 44.0))
    return out


def surface_point(state: BladeState, psi_deg: float, r: float, c: float, *, sign: float = 1.0) -> F64:
    """S(r, c) of the blade at nominal azimuth psi (hub frame, rotation sense ``sign``)."""
    psi = math.radians(psi_deg)
    zeta = math.radians(state.lag_deg)
    radial = np.array([math.cos(psi), sign * math.sin(psi), 0.0])
    motion = np.array([-math.sin(psi), sign * math.cos(psi), 0.0])
    u = math.cos(zeta) * radial - math.sin(zeta) * motion  # lagged: behind the nominal azimuth
    m = math.sin(zeta) * radial + math.cos(zeta) * motion
    s = r - E
    z = state.a * s + state.b * s * s
    dz = state.a + 2.0 * state.b * s
    axis = E * radial + s * u + z * np.array([0.0, 0.0, 1.0])
    span = (u + dz * np.array([0.0, 0.0, 1.0])) / math.sqrt(1.0 + dz * dz)
    up = np.array([0.0, 0.0, 1.0]) - span[2] * span
    up /= np.linalg.norm(up)
    phi = math.radians(float(state.pitch_deg(np.array([r]))[0]))
    chord = math.cos(phi) * m + math.sin(phi) * up
    return np.asarray(axis + c * chord, dtype=np.float64)


def points(
    markers: Sequence[MarkerSpec],
    states: Callable[[int, int], BladeState],
    *,
    revolutions: int,
    sign: float = 1.0,
    noise_mm: float = 0.0,
    seed: int = 0,
    drop: Sequence[tuple[int, int, int]] = (),
) -> PointTable:
    """Every marker in every frame (revolution, azimuth index) of ``states(rev, az)``; ``drop``
    leaves (revolution, azimuth_index, marker_id) out; Gaussian noise of ``noise_mm`` per axis."""
    rng = np.random.default_rng(seed)
    rev, az, mid, xyz = [], [], [], []
    dropped = set(drop)
    for k in range(revolutions):
        for i in range(M):
            st = states(k, i)
            for mk in markers:
                if (k, i, mk.id) in dropped:
                    continue
                rev.append(k)
                az.append(i)
                mid.append(mk.id)
                xyz.append(surface_point(st, i * 360.0 / M, mk.radius_mm, mk.chord_mm, sign=sign))
    p = np.array(xyz) + noise_mm * rng.standard_normal((len(xyz), 3))
    return PointTable(np.array(rev), np.array(az), np.array(mid), p)


def mode(r: F64) -> F64:
    """sin(pi x / 2), x = (r - e) / (R - e)."""
    return np.asarray(np.sin(0.5 * np.pi * (np.asarray(r) - E) / (R - E)), dtype=np.float64)
