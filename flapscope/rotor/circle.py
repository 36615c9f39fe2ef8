"""Plane and circle fits of one marker's positions over a revolution: the marker's own axis.

METHOD.md step 5: fit a plane to a marker's positions, project them into it, fit a
circle; the plane normal through the circle centre is that marker's axis. The fits
centre and scale the points before solving, check the rank, and raise
:class:`~flapscope.rotor.errors.FitError` on degenerate data (as scikit-image's
``CircleModel`` does), never returning NaNs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from flapscope.rotor._util import float_list, unit
from flapscope.rotor.errors import FitError

_COND_MAX = 1e10


@dataclass(frozen=True)
class Plane:
    """A least-squares plane: centroid (3,) mm, unit normal (3,), RMS out-of-plane distance mm."""

    centroid: NDArray[np.float64]
    normal: NDArray[np.float64]
    rms_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "centroid": float_list(self.centroid),
            "normal": float_list(self.normal),
            "rms_mm": self.rms_mm,
        }


@dataclass(frozen=True)
class Circle2D:
    """A circle in a plane: centre (2,) and radius in the input's unit, RMS radial residual."""

    center: NDArray[np.float64]
    radius: float
    rms: float
    arc_deg: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "center": float_list(self.center),
            "radius": self.radius,
            "rms": self.rms,
            "arc_deg": self.arc_deg,
        }


@dataclass(frozen=True)
class MarkerAxis:
    """One marker's axis: the normal of its plane through the centre of its circle.

    point_mm (3,): circle centre, same frame as the input points (mm).
    direction (3,): unit plane normal, oriented to positive dot with ``up``.
    radius_mm: circle radius; rms_plane_mm / rms_circle_mm: out-of-plane and in-plane
    RMS residuals; rms_mm: RMS 3D distance of the points from the fitted circle;
    arc_deg: the angle the points span about the centre (360 minus the largest gap).
    """

    marker_id: int
    point_mm: NDArray[np.float64]
    direction: NDArray[np.float64]
    radius_mm: float
    rms_plane_mm: float
    rms_circle_mm: float
    rms_mm: float
    n_points: int
    arc_deg: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "marker_id": self.marker_id,
            "point_mm": float_list(self.point_mm),
            "direction": float_list(self.direction),
            "radius_mm": self.radius_mm,
            "rms_plane_mm": self.rms_plane_mm,
            "rms_circle_mm": self.rms_circle_mm,
            "rms_mm": self.rms_mm,
            "n_points": self.n_points,
            "arc_deg": self.arc_deg,
        }


def fit_plane(xyz_mm: ArrayLike) -> Plane:
    """The total-least-squares plane through (n, 3) points (mm), by SVD of the centred points.

    Raises FitError ``too_few_points`` for n < 3 and ``degenerate`` for (nearly)
    coincident or collinear points. The normal's sign is arbitrary.
    """
    p = np.asarray(xyz_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"fit_plane: expected (n, 3) points, got shape {p.shape}")
    if p.shape[0] < 3:
        raise FitError("too_few_points", f"a plane needs at least 3 points, got {p.shape[0]}")
    c = p.mean(axis=0)
    q = p - c
    _, s, vt = np.linalg.svd(q, full_matrices=False)
    if s[0] == 0.0 or s[1] <= s[0] / _COND_MAX**0.5:
        raise FitError("degenerate", "the points are coincident or collinear: no plane is defined")
    normal = vt[2]
    rms = float(np.sqrt(np.mean((q @ normal) ** 2)))
    return Plane(centroid=c, normal=unit(normal), rms_mm=rms)


def _arc_coverage_deg(q: NDArray[np.float64]) -> float:
    ang = np.sort(np.arctan2(q[:, 1], q[:, 0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2.0 * np.pi]))
    return float(np.degrees(2.0 * np.pi - gaps.max()))


def fit_circle(xy: ArrayLike, *, min_arc_deg: float = 90.0) -> Circle2D:
    """The circle through (n, 2) points: algebraic (Kasa) fit refined by geometric least squares.

    The points are centred on their mean and scaled to unit RMS distance before solving,
    so the result does not depend on the unit or the offset. Raises FitError
    ``too_few_points`` (n < 3), ``degenerate`` (collinear points: rank-deficient
    algebraic system, or a radius over 1e6 times the points' spread) and ``short_arc``
    (the points span less than ``min_arc_deg`` about the centre, so centre and radius
    trade off against each other).
    """
    p = np.asarray(xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"fit_circle: expected (n, 2) points, got shape {p.shape}")
    n = p.shape[0]
    if n < 3:
        raise FitError("too_few_points", f"a circle needs at least 3 points, got {n}")
    m = p.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((p - m) ** 2, axis=1))))
    if scale == 0.0:
        raise FitError("degenerate", "all points coincide: no circle is defined")
    q = (p - m) / scale
    a = np.column_stack([q, np.ones(n)])
    b = np.sum(q**2, axis=1)
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] <= sv[0] / _COND_MAX:
        raise FitError("degenerate", "the points are collinear: no circle is defined")
    sol = np.linalg.lstsq(a, b, rcond=None)[0]
    centre0 = sol[:2] / 2.0
    r2 = sol[2] + centre0 @ centre0
    if not r2 > 0.0:
        raise FitError("degenerate", "the algebraic circle fit gave no real radius")
    x0 = np.array([centre0[0], centre0[1], np.sqrt(r2)])

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(np.hypot(q[:, 0] - x[0], q[:, 1] - x[1]) - x[2], dtype=np.float64)

    def jacobian(x: NDArray[np.float64]) -> NDArray[np.float64]:
        dx = q[:, 0] - x[0]
        dy = q[:, 1] - x[1]
        d = np.maximum(np.hypot(dx, dy), 1e-300)
        return np.column_stack([-dx / d, -dy / d, -np.ones(n)])

    res = least_squares(residuals, x0, jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x = res.x if res.success and np.all(np.isfinite(res.x)) else x0
    if not np.isfinite(x[2]) or abs(x[2]) > 1e6:
        raise FitError("degenerate", "the points are (nearly) collinear: the circle radius diverges")
    centre_q = x[:2]
    arc = _arc_coverage_deg(q - centre_q)
    if arc < min_arc_deg:
        raise FitError(
            "short_arc",
            f"the points span {arc:.1f} deg about the centre, less than {min_arc_deg:g} deg",
        )
    rms = float(np.sqrt(np.mean(residuals(x) ** 2))) * scale
    return Circle2D(center=m + centre_q * scale, radius=abs(float(x[2])) * scale, rms=rms, arc_deg=arc)


def plane_basis(normal: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors (e1, e2) such that (e1, e2, normal) is a right-handed orthonormal basis."""
    n = unit(normal)
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = unit(np.cross(helper, n))
    e2 = np.cross(n, e1)
    return e1, e2


def fit_marker_axis(
    xyz_mm: ArrayLike,
    *,
    marker_id: int,
    up: ArrayLike = (0.0, 0.0, 1.0),
    min_points: int = 4,
    min_arc_deg: float = 90.0,
) -> MarkerAxis:
    """One marker's axis from its (n, 3) positions (mm, any frame) over one or more revolutions.

    The plane normal is oriented to positive dot with ``up``, a direction the caller shares
    between markers so that their axes agree in sign (which way is the rotor's up is
    decided later, from the sense of rotation: :func:`flapscope.rotor.hub.build_hub_frame`). Raises FitError ``too_few_points`` for fewer than
    ``min_points`` positions (4: one more than a plane and a circle need, so that there
    is a residual), and the failures of :func:`fit_plane` and :func:`fit_circle`.
    """
    p = np.asarray(xyz_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"fit_marker_axis: expected (n, 3) points, got shape {p.shape}")
    if p.shape[0] < min_points:
        raise FitError(
            "too_few_points", f"marker {marker_id}: {p.shape[0]} positions, need at least {min_points}"
        )
    plane = fit_plane(p)
    normal = plane.normal
    if float(normal @ np.asarray(up, dtype=np.float64)) < 0.0:
        normal = -normal
    e1, e2 = plane_basis(normal)
    q = p - plane.centroid
    uv = np.column_stack([q @ e1, q @ e2])
    try:
        circle = fit_circle(uv, min_arc_deg=min_arc_deg)
    except FitError as exc:
        raise FitError(exc.reason, f"marker {marker_id}: {exc}") from exc
    centre = plane.centroid + circle.center[0] * e1 + circle.center[1] * e2
    d = p - centre
    axial = d @ normal
    radial = np.sqrt(np.maximum(np.sum(d**2, axis=1) - axial**2, 0.0))
    rms3 = float(np.sqrt(np.mean(axial**2 + (radial - circle.radius) ** 2)))
    return MarkerAxis(
        marker_id=int(marker_id),
        point_mm=centre,
        direction=normal,
        radius_mm=circle.radius,
        rms_plane_mm=plane.rms_mm,
        rms_circle_mm=circle.rms,
        rms_mm=rms3,
        n_points=int(p.shape[0]),
        arc_deg=circle.arc_deg,
    )
