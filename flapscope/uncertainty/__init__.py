"""The uncertainty budget of every published number (docs/uncertainty.md).

:mod:`flapscope.uncertainty.budget`: a vector of estimates' error as named linear parts
(:class:`Part`, :class:`Errors`), their algebra (linear maps, sums with what two vectors
share, stacking) and each estimate's :class:`Budget` (u, its type A and type B parts, the
Welch-Satterthwaite dof, Student's k95, U95, what dominates); the plain functions
:func:`combine`, :func:`welch_satterthwaite`, :func:`coverage_factor`, :func:`expand`.
:mod:`flapscope.uncertainty.factors`: the parts' makers (scatter over revolutions, a fit's
clusters, the calibration's basis) and the first-order errors of amplitudes and phases with
a (cos, sin) pair's noise floor.

It sits beside the science packages (not in analysis/) because rotor/ (flap, lead-lag) and
analysis/ (fits) both build on it, and analysis imports rotor.
"""

from flapscope.uncertainty.budget import (
    CALIBRATION,
    LEVEL,
    REFERENCE,
    SCATTER,
    Budget,
    Errors,
    Part,
    combine,
    coverage_factor,
    digest,
    expand,
    welch_satterthwaite,
)
from flapscope.uncertainty.factors import (
    amplitude_phase_errors,
    calibration_basis,
    cluster_factor,
    noise_floor,
    scatter_factor,
)

__all__ = [
    "CALIBRATION",
    "LEVEL",
    "REFERENCE",
    "SCATTER",
    "Budget",
    "Errors",
    "Part",
    "amplitude_phase_errors",
    "calibration_basis",
    "cluster_factor",
    "combine",
    "coverage_factor",
    "digest",
    "expand",
    "noise_floor",
    "scatter_factor",
    "welch_satterthwaite",
]
