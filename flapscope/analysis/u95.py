"""The expanded uncertainty (95 %) of a blade comparison, from its scatter over revolutions.

Type A only, for now: a quantity (a track split, a cone, a tilt) is computed again from each
revolution's flap alone; its standard uncertainty is the scatter of those values over the
n revolutions, u = s / sqrt(n), and U95 = t(0.975, n - 1) u with Student's t for n - 1
degrees of freedom (k = 12.7 for 2 revolutions, 2.26 for 10, 1.98 for 100). The shared
uncertainty budget (type A and type B, from the calibration's and the centres'
covariances) replaces this in one place: :func:`expanded_u95` already takes a type-B
standard uncertainty and combines the two by Welch-Satterthwaite.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from scipy.special import stdtrit

#: How U95 is made here, in words (rotor.json ``u95.method``).
U95_METHOD = (
    "type A: the quantity computed again from each revolution alone, u = s / sqrt(n) over the n "
    "revolutions, U95 = t(0.975, n - 1) u (Student)"
)


def student_k95(dof: float) -> float:
    """The coverage factor t(0.975, dof) of a 95 % two-sided interval (inf for dof < 1)."""
    if not dof >= 1.0:
        return math.inf
    return float(stdtrit(dof, 0.975))


def expanded_u95(revolution_values: Iterable[float], *, type_b: float | None = None) -> float | None:
    """U95 of a quantity from its (n,) values revolution by revolution (NaN ones dropped).

    ``type_b``: a type-B standard uncertainty to combine (None: type A alone). None when
    fewer than two revolutions give a value and there is no type B.
    """
    v = np.asarray([x for x in revolution_values if x is not None and np.isfinite(x)], dtype=np.float64)
    n = int(v.size)
    if n < 2:
        return None if type_b is None else 2.0 * float(type_b)
    u_a = float(np.std(v, ddof=1)) / math.sqrt(n)
    if type_b is None or type_b <= 0.0:
        return student_k95(n - 1) * u_a
    u_c = math.hypot(u_a, float(type_b))
    dof = math.inf if u_a == 0.0 else u_c**4 / (u_a**4 / (n - 1))
    return (1.959963984540054 if math.isinf(dof) else student_k95(dof)) * u_c


def within_noise(value: float | None, u95: float | None) -> bool | None:
    """Whether |value| is under its U95 (None when either is unknown)."""
    if value is None or u95 is None:
        return None
    return abs(value) < u95


__all__ = ["U95_METHOD", "expanded_u95", "student_k95", "within_noise"]
