"""Flap physics of the synthetic rotor: the blade's shape at a state, azimuth and revolution.

A blade's quarter-chord line, measured by arc length s from the flap hinge, deflects
along the hub Z axis by ``w(s) = a g_r(s) + b g_e(s)`` mm: ``g_r`` is the rigid rotation
about the hinge, ``g_e`` the elastic bending shape (a quartic with zero deflection and
slope at the hinge, the static shape of a uniformly loaded cantilever), both normalised
to 1 at the tuning radius. The line keeps its length, so it moves inwards as it flaps.
See :class:`flapscope.synth.config.FlapConfig` for the terms of ``a`` and ``b``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.synth.config import FlapConfig, RotorConfig, State

F64 = NDArray[np.float64]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)


@dataclass(frozen=True)
class RevolutionScatter:
    """One revolution's random departure from the model (mm at the tuning radius, deg)."""

    coning_mm: float = 0.0
    one_per_rev_cos_mm: float = 0.0
    one_per_rev_sin_mm: float = 0.0
    elastic_mm: float = 0.0
    lag_deg: float = 0.0
    twist_unit: float = 0.0  # a unit normal draw for the twist's scatter (RotorConfig.torsion)

    @staticmethod
    def draw(flap: FlapConfig, state: State, rng: np.random.Generator) -> RevolutionScatter:
        """A revolution's scatter for ``state``; the same draws whatever the state's role."""
        z = rng.standard_normal(5)
        tz = float(rng.standard_normal())  # drawn after the five: those stay as they were
        if state.role == "reference":
            sigma = flap.reference_scatter_tip_mm
            return RevolutionScatter(
                sigma * z[0], sigma / 3 * z[1], sigma / 3 * z[2], 0.0, flap.lag_scatter_deg * z[4], tz
            )
        c = effective_collective(flap, state)
        sigma = flap.scatter_tip_mm + flap.scatter_low_collective_mm * math.exp(-max(c, 0.0))
        return RevolutionScatter(
            0.8 * sigma * z[0],
            0.4 * sigma * z[1],
            0.4 * sigma * z[2],
            0.4 * sigma * z[3],
            flap.lag_scatter_deg * z[4],
            tz,
        )


@dataclass(frozen=True)
class BladeShape:
    """A blade at one instant: flap amplitudes (mm at the tuning radius) and angles (deg)."""

    rigid_mm: float
    elastic_mm: float
    lag_deg: float  # in-plane angle behind the nominal azimuth, about the hinge
    pitch_deg: float  # feathering about the quarter-chord line, nose up positive
    azimuth_deg: float  # the blade's actual azimuth, in the direction of rotation
    twist_tip_deg: float = 0.0  # elastic twist at the tip (RotorConfig.torsion; 0 without)


def effective_collective(flap: FlapConfig, state: State) -> float:
    """Collective (deg) the blade really has: actuator backlash shifts 'up' and 'down'."""
    if state.collective_approach == "down":
        return state.collective_deg + flap.backlash_deg / 2.0
    if state.collective_approach == "up":
        return state.collective_deg - flap.backlash_deg / 2.0
    return state.collective_deg


def blade_shape(
    flap: FlapConfig,
    rotor: RotorConfig,
    state: State,
    azimuth_deg: float,
    scatter: RevolutionScatter | None = None,
) -> BladeShape:
    """The blade's shape at ``azimuth_deg`` in ``state``; ``scatter`` None gives the model."""
    psi = math.radians(azimuth_deg)
    sc = scatter or RevolutionScatter()
    if state.role == "reference":
        rigid = flap.reference_tip_mm
        elastic = 0.0
        lag = 0.0
        pitch = 0.0
    else:
        c = effective_collective(flap, state)
        mean = flap.mean_tip_mm[0] + flap.mean_tip_mm[1] * c + flap.mean_tip_mm[2] * c * c
        rigid = (1.0 - flap.elastic_fraction) * mean
        elastic = flap.elastic_fraction * mean
        a1 = flap.one_per_rev_mm[0] + flap.one_per_rev_mm[1] * c
        rigid += a1 * math.cos(psi - math.radians(flap.one_per_rev_phase_deg))
        for k, (amp, ph) in enumerate(zip(flap.harmonics_mm, flap.harmonic_phases_deg, strict=True), start=2):
            elastic += amp * math.cos(k * psi - math.radians(ph))
        s_t = flap.tuning_radius_mm - rotor.hinge_offset_mm
        cyc = flap.cyclic_gain * math.radians(state.cyclic_deg) * s_t
        rigid += cyc * math.cos(psi - math.radians(flap.cyclic_lag_deg))
        lag = flap.lag_deg[0] + flap.lag_deg[1] * c + flap.lag_one_per_rev_deg * math.cos(psi)
        pitch = c + state.cyclic_deg * math.cos(psi)
    rigid += sc.coning_mm + sc.one_per_rev_cos_mm * math.cos(psi) + sc.one_per_rev_sin_mm * math.sin(psi)
    elastic += sc.elastic_mm
    twist = 0.0
    t = rotor.torsion
    if t is not None:
        if state.role == "reference":
            twist = t.scatter_tip_deg / 3.0 * sc.twist_unit
        else:
            c = effective_collective(flap, state)
            twist = t.mean_tip_deg[0] + t.mean_tip_deg[1] * c + t.scatter_tip_deg * sc.twist_unit
            for k, (amp, ph) in enumerate(t.harmonics, start=1):
                twist += amp * math.cos(k * psi - math.radians(ph))
            twist += (
                t.cyclic_tip_deg_per_deg * state.cyclic_deg * math.cos(psi - math.radians(t.cyclic_phase_deg))
            )
    return BladeShape(rigid, elastic, lag + sc.lag_deg, pitch, azimuth_deg, twist)


def section_pitch_deg(rotor: RotorConfig, shape: BladeShape, s: F64) -> F64:
    """The pitch (deg) of the blade's sections at arc lengths ``s`` (N,) mm from the hinge: the
    blade's pitch, its built-in twist and its elastic twist (RotorConfig.torsion)."""
    s = np.asarray(s, dtype=np.float64)
    t = rotor.torsion
    if t is None:
        return np.full(s.shape, shape.pitch_deg)
    x = s / rotor.blade_span_mm
    return np.asarray(
        shape.pitch_deg + t.builtin_tip_deg * x + shape.twist_tip_deg * np.sin(0.5 * np.pi * x),
        dtype=np.float64,
    )


def _phi(xi: F64) -> F64:
    return xi * xi * (6.0 - 4.0 * xi + xi * xi) / 3.0


def _dphi(xi: F64) -> F64:
    return (12.0 * xi - 12.0 * xi * xi + 4.0 * xi**3) / 3.0


@dataclass(frozen=True)
class ShapeBasis:
    """The two deflection shapes of a rotor, normalised at the tuning radius."""

    span_mm: float  # hinge to tip, L
    tuning_s_mm: float  # arc length of the tuning radius from the hinge

    @staticmethod
    def of(rotor: RotorConfig, flap: FlapConfig) -> ShapeBasis:
        return ShapeBasis(rotor.blade_span_mm, flap.tuning_radius_mm - rotor.hinge_offset_mm)

    def deflection(self, shape: BladeShape, s: F64) -> F64:
        """w(s), mm along hub Z, at arc lengths ``s`` (mm from the hinge)."""
        big_l = self.span_mm
        g_e = _phi(s / big_l) / float(_phi(np.array(self.tuning_s_mm / big_l)))
        return shape.rigid_mm * s / self.tuning_s_mm + shape.elastic_mm * g_e

    def slope(self, shape: BladeShape, s: F64) -> F64:
        """dw/ds (dimensionless) at ``s``."""
        big_l = self.span_mm
        dg_e = _dphi(s / big_l) / (big_l * float(_phi(np.array(self.tuning_s_mm / big_l))))
        return shape.rigid_mm / self.tuning_s_mm + shape.elastic_mm * dg_e

    def inplane(self, shape: BladeShape, s: F64) -> F64:
        """Distance along the (lagged) blade direction from the hinge: the integral of
        sqrt(1 - w'^2) over [0, s], by 12-point Gauss-Legendre quadrature (exact to 1e-9 mm)."""
        s = np.asarray(s, dtype=np.float64)
        t = 0.5 * (_GL_X[None, :] + 1.0) * s[..., None]
        w1 = self.slope(shape, t)
        return np.asarray(0.5 * s * np.sum(_GL_W * np.sqrt(1.0 - w1 * w1), axis=-1), dtype=np.float64)
