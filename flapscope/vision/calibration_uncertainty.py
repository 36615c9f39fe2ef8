"""How the calibration's own uncertainty moves triangulated points (docs/calibration.md).

A solved calibration may carry the covariance Sigma_p of its rig parameters (names as in
:func:`flapscope.vision.calibration_bundle.rig_parameter_names`: ``left.fx`` ... ``T.z``).
:func:`calibration_point_covariance` gives each triangulated point's covariance due to it,
linearised: J_p Sigma_p J_p', J_p = dX/dp (3, P) the Jacobian of the point that
:func:`flapscope.vision.triangulate.triangulate_points` returns with respect to the
parameters, the image positions held fixed. This is a covariance shared by all points
and frames measured with one calibration (a systematic error, not noise that averages
out over repeated frames): add it to the per-point covariance from the centres' noise
(``Triangulated.cov_mm2``) for a point's total uncertainty, but do not divide it by the
number of frames averaged.

Derivation: triangulate_points takes X minimising sum_c w_c |u_c(p) - pi_c(X; p)|^2 in
each camera's ideal (undistorted) pixels, u_c = K_c undistort(uv_c; K_c, d_c) the
measured centre and pi_c the pinhole projection (the right camera through R, T). At the
minimum J_X' W (u - pi) = 0, J_X = dpi/dX (4, 3); differentiating in p (the residual is
small, so its second-order term is dropped): dX/dp = (J_X' W J_X)^-1 J_X' W (du/dp - dpi/dp).
du/dp comes from the distortion model by the implicit-function theorem:
dn/dp = -(duv/dn)^-1 duv/dp for the normalised point n that distorts to uv. All
derivatives come from ``cv2.projectPoints``, for all N points of a frame at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, CameraModel
from flapscope.formats.models import ParameterCovariance
from flapscope.uncertainty import calibration_basis, digest
from flapscope.vision.triangulate import triangulate_points

F64 = NDArray[np.float64]

_INTRINSICS = ("fx", "fy", "cx", "cy")
_DIST = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tx", "ty")
_AXES = ("x", "y", "z")
_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-14)


@lru_cache(maxsize=256)
def _slot(name: str) -> tuple[str, int]:
    """(block, index) of a parameter name: block 'left'/'right' (index into fx fy cx cy
    then dist), 'rvec' or 'T' (index 0-2); ValueError for a name not of docs/calibration.md."""
    side, _, what = name.partition(".")
    if side in ("left", "right"):
        if what in _INTRINSICS:
            return side, _INTRINSICS.index(what)
        if what in _DIST:
            return side, 4 + _DIST.index(what)
    if side == "rvec_rad" and what in _AXES:
        return "rvec", _AXES.index(what)
    if side == "T" and what in _AXES:
        return "T", _AXES.index(what)
    raise ValueError(f"unknown calibration parameter {name!r} (see docs/calibration.md)")


def parameter_vector(calibration: Calibration, names: Sequence[str]) -> F64:
    """(P,) the values of the named parameters in ``calibration`` (px, -, rad, mm)."""
    rvec = np.asarray(cv2.Rodrigues(calibration.R_array)[0], dtype=np.float64).ravel()
    out = np.zeros(len(names))
    for i, name in enumerate(names):
        block, k = _slot(name)
        if block == "rvec":
            out[i] = rvec[k]
        elif block == "T":
            out[i] = calibration.T[k]
        else:
            cam: CameraModel = getattr(calibration, block)
            K = cam.K_array
            values = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *cam.dist]
            if k >= len(values):
                raise ValueError(
                    f"{name}: the calibration's {block} dist has only {len(cam.dist)} coefficients"
                )
            out[i] = values[k]
    return out


def with_parameters(calibration: Calibration, values: Mapping[str, float]) -> Calibration:
    """``calibration`` with the named parameters set to ``values`` (no covariance kept)."""
    cams = {"left": calibration.left, "right": calibration.right}
    arrays = {s: (c.K_array, c.dist_array.copy()) for s, c in cams.items()}
    rvec = np.asarray(cv2.Rodrigues(calibration.R_array)[0], dtype=np.float64).ravel()
    T = calibration.T_array.copy()
    for name, v in values.items():
        block, k = _slot(name)
        if block == "rvec":
            rvec[k] = v
        elif block == "T":
            T[k] = v
        else:
            K, d = arrays[block]
            if k < 4:
                K[(0, 1, 0, 1)[k], (0, 1, 2, 2)[k]] = v
            elif k - 4 < d.size:
                d[k - 4] = v
            else:
                raise ValueError(f"{name}: the calibration's {block} dist has only {d.size} coefficients")
    R = np.asarray(cv2.Rodrigues(rvec)[0], dtype=np.float64)
    return Calibration(
        image_size=calibration.image_size,
        left=CameraModel.from_arrays(*arrays["left"]),
        right=CameraModel.from_arrays(*arrays["right"]),
        R=tuple(tuple(float(x) for x in row) for row in R),  # type: ignore[arg-type]
        T=(float(T[0]), float(T[1]), float(T[2])),
        rms_px=calibration.rms_px,
    )


def _measured_ideal(uv: F64, cam: CameraModel) -> tuple[F64, F64]:
    """Ideal pixels u (N, 2) of distorted centres uv (N, 2), and du/d(fx fy cx cy dist)
    (N, 2, 4 + len(dist)) with uv held fixed."""
    K, d = cam.K_array, cam.dist_array
    n = np.asarray(cv2.undistortPoints(uv.reshape(-1, 1, 2), K, d, criteria=_CRIT), np.float64).reshape(-1, 2)
    pts = np.column_stack([n, np.ones(len(n))])
    _, jac = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, d)
    jac = np.asarray(jac, dtype=np.float64).reshape(len(n), 2, -1)
    a = jac[:, :, 3:5]  # d(uv)/dn: the derivative in the point's x, y at z = 1
    b = jac[:, :, 6:]  # d(uv)/d(fx fy cx cy dist) at fixed n
    dn = -np.linalg.solve(a, b)  # (N, 2, 4 + nd)
    f = np.array([K[0, 0], K[1, 1]])
    du = f[None, :, None] * dn
    du[:, 0, 0] += n[:, 0]
    du[:, 1, 1] += n[:, 1]
    du[:, 0, 2] += 1.0
    du[:, 1, 3] += 1.0
    u = n * f + np.array([K[0, 2], K[1, 2]])
    return u, du


def point_parameter_jacobian(
    uv_left: F64,
    uv_right: F64,
    calibration: Calibration,
    parameters: Sequence[str],
    *,
    xyz: F64 | None = None,
    sigma_px: F64 | float | None = None,
) -> F64:
    """dX/dp (N, 3, P): how each triangulated point (mm, rig frame) moves with each named
    calibration parameter (per px, per unit coefficient, per rad, per mm), the centres
    held fixed. Arguments as :func:`calibration_point_covariance`."""
    ul = np.asarray(uv_left, dtype=np.float64).reshape(-1, 2)
    ur = np.asarray(uv_right, dtype=np.float64).reshape(-1, 2)
    n = ul.shape[0]
    if n == 0:
        return np.zeros((0, 3, len(parameters)))
    if xyz is None:
        x = triangulate_points(ul, ur, calibration, sigma_px=sigma_px).xyz
    else:
        x = np.asarray(xyz, dtype=np.float64).reshape(n, 3)
    zero5 = np.zeros(5)
    K1, K2 = calibration.left.K_array, calibration.right.K_array
    rvec = np.asarray(cv2.Rodrigues(calibration.R_array)[0], dtype=np.float64).ravel()
    # Ideal projections of X and their derivatives: columns rvec(3) tvec(3) f(2) c(2) dist.
    _, jl = cv2.projectPoints(x, np.zeros(3), np.zeros(3), K1, zero5)
    _, jr = cv2.projectPoints(x, rvec, calibration.T_array, K2, zero5)
    jl = np.asarray(jl, dtype=np.float64).reshape(n, 2, -1)
    jr = np.asarray(jr, dtype=np.float64).reshape(n, 2, -1)
    jx = np.concatenate([jl[:, :, 3:6], jr[:, :, 3:6] @ calibration.R_array], axis=1)  # (N, 4, 3)
    measured = {
        "left": _measured_ideal(ul, calibration.left)[1],
        "right": _measured_ideal(ur, calibration.right)[1],
    }
    ideal = {"left": jl, "right": jr}
    dr = np.zeros((n, 4, len(parameters)))  # d(u - pi)/dp
    for i, name in enumerate(parameters):
        block, k = _slot(name)
        if block in ("left", "right"):
            du = measured[block]
            if k >= du.shape[2]:
                raise ValueError(f"{name}: the calibration's {block} dist has too few coefficients")
            rows = slice(0, 2) if block == "left" else slice(2, 4)
            dr[:, rows, i] = du[:, :, k] - (ideal[block][:, :, 6 + k] if k < 4 else 0.0)
        elif block == "rvec":
            dr[:, 2:4, i] = -jr[:, :, k]
        else:
            dr[:, 2:4, i] = -jr[:, :, 3 + k]
    if sigma_px is None:
        w = np.ones((n, 4))
    else:
        s = np.asarray(sigma_px, dtype=np.float64)
        s2 = np.broadcast_to(s, (n,)) if s.ndim <= 1 else s.reshape(n, 2)
        sl, sr = (s2, s2) if s2.ndim == 1 else (s2[:, 0], s2[:, 1])
        w = 1.0 / np.stack([sl, sl, sr, sr], axis=1) ** 2
    jtw = jx.transpose(0, 2, 1) * w[:, None, :]
    return np.asarray(np.linalg.solve(jtw @ jx, jtw @ dr), dtype=np.float64)


def calibration_point_covariance(
    uv_left: F64,
    uv_right: F64,
    calibration: Calibration,
    *,
    covariance: ParameterCovariance | None = None,
    xyz: F64 | None = None,
    sigma_px: F64 | float | None = None,
) -> F64:
    """Each triangulated point's covariance (N, 3, 3) mm^2, rig frame, due to the calibration.

    ``uv_left``, ``uv_right``: (N, 2) float64 px (x, y), distorted, matched centres as
    triangulate_points takes them. ``covariance`` defaults to ``calibration.covariance``
    (parameters named as docs/calibration.md; any subset: the others are taken as exact);
    ValueError if there is none. ``xyz`` (N, 3) mm: the points already triangulated from
    these centres with this calibration (computed here when None). ``sigma_px`` (scalar,
    (N,) or (N, 2) px) weights the two images as triangulate_points does (only their
    ratio matters). Linearised (J_p Sigma_p J_p', J_p = :func:`point_parameter_jacobian`);
    see the module docstring. About 0.25 ms a call for N = 17 with ``xyz`` given, 0.6 ms
    without (docs/calibration.md).
    """
    cov_p = covariance if covariance is not None else calibration.covariance
    if cov_p is None:
        raise ValueError("the calibration has no covariance: solve it with method='bundle'")
    jac = point_parameter_jacobian(
        uv_left, uv_right, calibration, cov_p.parameters, xyz=xyz, sigma_px=sigma_px
    )
    out = jac @ cov_p.array @ jac.transpose(0, 2, 1)
    return np.asarray(0.5 * (out + out.transpose(0, 2, 1)), dtype=np.float64)


@dataclass(frozen=True)
class CalibrationBasis:
    """A calibration's uncertainty as P' independent one-sigma directions of its parameters.

    parameters: the covariance's names; basis (P, P'): L with L L' = Sigma_p
    (:func:`flapscope.uncertainty.calibration_basis`); name: the identity of the type B part
    it gives every estimate made with this calibration ("calibration:<digest of the
    calibration and its covariance>"), so that two results of one calibration share it.
    """

    parameters: tuple[str, ...]
    basis: F64
    name: str

    @property
    def size(self) -> int:
        """P', the number of independent directions."""
        return int(self.basis.shape[1])

    @classmethod
    def of(cls, calibration: Calibration) -> CalibrationBasis | None:
        """The calibration's basis, or None when it has no covariance."""
        cov = calibration.covariance
        if cov is None:
            return None
        values = parameter_vector(calibration, cov.parameters)
        name = "calibration:" + digest(values, cov.array, ",".join(cov.parameters))
        return cls(tuple(cov.parameters), calibration_basis(cov.array), name)


def point_sensitivity(
    uv_left: F64,
    uv_right: F64,
    calibration: Calibration,
    basis: CalibrationBasis,
    *,
    xyz: F64 | None = None,
    sigma_px: F64 | float | None = None,
) -> F64:
    """(N, 3, P') mm: how each triangulated point (rig frame) moves for a one-sigma move of the
    calibration along each of ``basis``'s directions: dX/dp L. Arguments as
    :func:`calibration_point_covariance`; the product of a row with itself is its covariance."""
    jac = point_parameter_jacobian(
        uv_left, uv_right, calibration, basis.parameters, xyz=xyz, sigma_px=sigma_px
    )
    return np.asarray(jac @ basis.basis, dtype=np.float64)
