"""Accuracy figures: flap error to flap-angle error, true RMS, and the paper's Table 3 comparison.

METHOD.md step 10. The paper turns a flap error dh into a flap-angle error by the law of
cosines (its equation 19), phi = arccos((2 L^2 - dh^2) / (2 L^2)) with L = 2100 - 150 mm
(its "blade length" is the tip radius here; the result reproduces every row of its
Table 3). Its Table 3 compares tip flap at 0 deg azimuth, relative to the 1 deg
collective state, with a monocular reference; its "RMS" row (0.983 mm, 0.030 deg) is not
the RMS of the rows above it, which :func:`summarise_errors` computes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.rotor.errors import FitError

#: The paper's Table 3: (collective deg, flap error mm, flap-angle error deg), as printed.
PAPER_TABLE3: tuple[tuple[float, float, float], ...] = (
    (0.0, 3.058, 0.090),
    (1.0, 0.000, 0.000),
    (2.0, -0.444, 0.013),
    (3.0, 0.943, 0.028),
    (4.0, 0.326, 0.010),
    (5.0, 0.734, 0.022),
    (6.0, -0.315, 0.009),
    (7.0, 0.081, 0.002),
    (8.0, -1.691, 0.050),
    (8.5, -2.339, 0.069),
)
#: The paper's printed "RMS" row of Table 3 (mm, deg) and the flap-angle figure of its text (deg).
PAPER_TABLE3_PRINTED_RMS: tuple[float, float] = (0.983, 0.030)
PAPER_TEXT_ANGLE_RMS_DEG = 0.0304
PAPER_BLADE_LENGTH_MM = 2100.0
PAPER_HINGE_LENGTH_MM = 150.0


def flap_angle_deg(
    dh_mm: ArrayLike,
    *,
    blade_length_mm: float = PAPER_BLADE_LENGTH_MM,
    hinge_length_mm: float = PAPER_HINGE_LENGTH_MM,
) -> NDArray[np.float64]:
    """The flap-angle error (deg, >= 0) of flap errors dh (mm), the paper's equation 19.

    phi = arccos((2 L^2 - dh^2) / (2 L^2)), L = blade_length - hinge_length, computed as
    the identical 2 arcsin(|dh| / (2 L)), which keeps its digits for small dh. Raises
    ValueError when |dh| > 2 L (no such triangle) or L <= 0.
    """
    length = float(blade_length_mm) - float(hinge_length_mm)
    if length <= 0.0:
        raise ValueError(
            f"blade length {blade_length_mm} mm must exceed the hinge length {hinge_length_mm} mm"
        )
    dh = np.abs(np.asarray(dh_mm, dtype=np.float64))
    if np.any(dh > 2.0 * length) or not np.all(np.isfinite(dh)):
        raise ValueError(f"flap errors must be finite and at most 2 L = {2 * length:g} mm")
    return np.asarray(np.degrees(2.0 * np.arcsin(dh / (2.0 * length))), dtype=np.float64)


def rms(values: ArrayLike) -> float:
    """The root mean square of (n,) values; FitError ``too_few_points`` for none."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise FitError("too_few_points", "the RMS of no values is undefined")
    if not np.all(np.isfinite(v)):
        raise ValueError("rms: NaN or infinite values")
    return float(np.sqrt(np.mean(v**2)))


def flap_rms_error(estimated_mm: ArrayLike, truth_mm: ArrayLike) -> float:
    """The RMS of estimated minus true flap (mm) over matching arrays of any one shape."""
    e = np.asarray(estimated_mm, dtype=np.float64)
    t = np.asarray(truth_mm, dtype=np.float64)
    if e.shape != t.shape:
        raise ValueError(f"flap_rms_error: estimated {e.shape} and truth {t.shape} differ in shape")
    return rms(e - t)


@dataclass(frozen=True)
class ErrorSummary:
    """Figures of a set of flap errors (mm) and their flap-angle errors (deg).

    rms_mm over all rows; rms_excl_base_mm over the rows other than the base (whose
    relative error is zero by construction), or None without a base; mean_abs_mm,
    max_abs_mm, mean_mm (the bias); rms_angle_deg, mean_angle_deg likewise for angles.
    """

    n: int
    rms_mm: float
    rms_excl_base_mm: float | None
    mean_abs_mm: float
    max_abs_mm: float
    mean_mm: float
    rms_angle_deg: float
    rms_angle_excl_base_deg: float | None
    mean_angle_deg: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def summarise_errors(
    errors_mm: ArrayLike,
    *,
    base_index: int | None = None,
    blade_length_mm: float = PAPER_BLADE_LENGTH_MM,
    hinge_length_mm: float = PAPER_HINGE_LENGTH_MM,
) -> ErrorSummary:
    """True RMS and friends of (n,) flap errors and the flap-angle errors they convert to."""
    e = np.asarray(errors_mm, dtype=np.float64).ravel()
    ang = flap_angle_deg(e, blade_length_mm=blade_length_mm, hinge_length_mm=hinge_length_mm)
    others = None if base_index is None else np.delete(np.arange(e.size), base_index)
    return ErrorSummary(
        n=int(e.size),
        rms_mm=rms(e),
        rms_excl_base_mm=None if others is None else rms(e[others]),
        mean_abs_mm=float(np.mean(np.abs(e))) if e.size else 0.0,
        max_abs_mm=float(np.max(np.abs(e))) if e.size else 0.0,
        mean_mm=float(np.mean(e)) if e.size else 0.0,
        rms_angle_deg=rms(ang),
        rms_angle_excl_base_deg=None if others is None else rms(ang[others]),
        mean_angle_deg=float(np.mean(ang)),
    )


@dataclass(frozen=True)
class AccuracyRow:
    """One state of a Table-3-style comparison (mm, deg): tip flap measured and reference,
    both relative to the base state, their difference and its flap-angle error."""

    collective_deg: float
    measured_mm: float
    reference_mm: float
    measured_rel_mm: float
    reference_rel_mm: float
    error_mm: float
    angle_error_deg: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class AccuracyReport:
    """Rows of a Table-3-style comparison and the summary (true RMS) of their errors."""

    rows: tuple[AccuracyRow, ...]
    base_collective_deg: float
    summary: ErrorSummary

    def to_dict(self) -> dict[str, Any]:
        return {
            "base_collective_deg": self.base_collective_deg,
            "rows": [r.to_dict() for r in self.rows],
            "summary": self.summary.to_dict(),
        }


def table3_report(
    collective_deg: Sequence[float],
    measured_tip_mm: Sequence[float],
    reference_tip_mm: Sequence[float],
    *,
    base_collective_deg: float = 1.0,
    blade_length_mm: float = PAPER_BLADE_LENGTH_MM,
    hinge_length_mm: float = PAPER_HINGE_LENGTH_MM,
) -> AccuracyReport:
    """Compare measured tip flap with a reference series the way the paper's Table 3 does.

    Both series are taken relative to their value at ``base_collective_deg`` (the
    paper's 1 deg state), the error is measured minus reference, and each error becomes a
    flap-angle error. Raises ValueError when the lengths differ or the base state is
    absent (or present twice).
    """
    c = np.asarray(collective_deg, dtype=np.float64)
    m = np.asarray(measured_tip_mm, dtype=np.float64)
    r = np.asarray(reference_tip_mm, dtype=np.float64)
    if not (c.shape == m.shape == r.shape) or c.ndim != 1:
        raise ValueError("table3_report: collective, measured and reference must be 1-D and of one length")
    base = np.flatnonzero(np.isclose(c, base_collective_deg, rtol=0.0, atol=1e-9))
    if base.size != 1:
        raise ValueError(
            f"table3_report: the base collective {base_collective_deg} deg must appear exactly once"
        )
    b = int(base[0])
    m_rel = m - m[b]
    r_rel = r - r[b]
    err = m_rel - r_rel
    ang = flap_angle_deg(err, blade_length_mm=blade_length_mm, hinge_length_mm=hinge_length_mm)
    rows = tuple(
        AccuracyRow(
            float(c[i]),
            float(m[i]),
            float(r[i]),
            float(m_rel[i]),
            float(r_rel[i]),
            float(err[i]),
            float(ang[i]),
        )
        for i in range(c.size)
    )
    summary = summarise_errors(
        err, base_index=b, blade_length_mm=blade_length_mm, hinge_length_mm=hinge_length_mm
    )
    return AccuracyReport(rows=rows, base_collective_deg=float(base_collective_deg), summary=summary)
