"""One azimuth's flap mode: the fitted polynomial, its figures and its uncertainty.

The result type of :func:`flapscope.analysis.modes.fit_mode` (METHOD.md step 7), with the
errors the flaps' budget carries through the (linear) fit: the coefficients' U95, the
fitted flap's at any r/R (a curve's band), and its JSON.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.rotor._util import float_list
from flapscope.rotor.errors import FitError
from flapscope.uncertainty import Budget, Errors


class ModeFitFailure(FitError):
    """A mode fit that cannot be trusted: too few distinct radii, bad weights, ill-conditioned."""


@dataclass(frozen=True)
class ModeFit:
    """One azimuth's flap mode: h(x) = sum_k coefficients[k] x^k (mm), x = r/R.

    order p; hinge_r_over_R x_h (h(x_h) = 0 exactly, to rounding); r_over_R, flap_mm,
    residuals_mm: (n,) data and data minus fit; rms_mm: RMS of the residuals (unweighted,
    as the paper reports); dof = n - p (p free coefficients after the constraint);
    cond: condition number of the scaled (augmented) KKT matrix; coef_cov (p+1, p+1) mm^2: the
    coefficients' covariance (from the weights if weighted, else scaled by the residual
    variance); coef_boot_std (p+1,): scatter of the coefficients over bootstrap
    resamples of the revolutions (None when not computed), from n_boot resamples.
    errors: the coefficients' errors (:mod:`flapscope.uncertainty`) carried from the flap
    table's through the fit (which is linear in the flaps), correlations between markers
    and the calibration's part included; None when the flaps came without errors.
    """

    order: int
    coefficients: NDArray[np.float64]
    hinge_r_over_R: float
    r_over_R: NDArray[np.float64]
    flap_mm: NDArray[np.float64]
    residuals_mm: NDArray[np.float64]
    rms_mm: float
    dof: int
    cond: float
    coef_cov: NDArray[np.float64]
    weighted: bool
    azimuth_index: int | None = None
    azimuth_deg: float | None = None
    coef_boot_std: NDArray[np.float64] | None = None
    n_boot: int = 0
    errors: Errors | None = None

    def coef_budget(self) -> Budget | None:
        """The coefficients' uncertainty budgets (None without errors)."""
        return None if self.errors is None else self.errors.budget()

    def station_errors(self, r_over_R: ArrayLike) -> Errors | None:
        """The errors of the fitted flap at r/R values (m,), or None without errors."""
        if self.errors is None:
            return None
        x = np.atleast_1d(np.asarray(r_over_R, dtype=np.float64))
        return self.errors.linear(np.vander(x, self.order + 1, increasing=True))

    def evaluate(self, r_over_R: ArrayLike) -> NDArray[np.float64]:
        """The fitted flap (mm) at r/R values (any shape)."""
        return np.asarray(
            np.polynomial.polynomial.polyval(np.asarray(r_over_R, dtype=np.float64), self.coefficients)
        )

    def evaluate_se(self, r_over_R: ArrayLike) -> NDArray[np.float64]:
        """The fitted flap's standard error (mm) at r/R values, from ``coef_cov``: (m,)."""
        x = np.atleast_1d(np.asarray(r_over_R, dtype=np.float64))
        v = np.vander(x, self.order + 1, increasing=True)
        return np.asarray(np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", v, self.coef_cov, v), 0.0)))

    def coefficients_mm_units(self, tip_radius_mm: float) -> NDArray[np.float64]:
        """The coefficients for r in mm: b_k = a_k / R^k (mm^(1-k))."""
        return np.asarray(self.coefficients / tip_radius_mm ** np.arange(self.order + 1), dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {
            "azimuth_index": self.azimuth_index,
            "azimuth_deg": self.azimuth_deg,
            "order": self.order,
            "basis": "h(r) = sum_k a_k (r/R)^k, mm",
            "coefficients": float_list(self.coefficients),
            "coef_se": float_list(self.coef_se()),
            "coef_boot_std": None if self.coef_boot_std is None else float_list(self.coef_boot_std),
            "n_boot": self.n_boot,
            "hinge_r_over_R": self.hinge_r_over_R,
            "rms_mm": self.rms_mm,
            "dof": self.dof,
            "cond": self.cond,
            "weighted": self.weighted,
            "r_over_R": float_list(self.r_over_R),
            "flap_mm": float_list(self.flap_mm),
            "residuals_mm": float_list(self.residuals_mm),
            "coef_cov": float_list(self.coef_cov),
            **self._u_dict(),
        }

    def _u_dict(self) -> dict[str, Any]:
        """The coefficients' U95, their combined covariance and its coverage factor (a curve's
        band at x is u_k95 sqrt(v' u_cov v), v = (1, x, ..., x^P)), and the errors."""
        if self.errors is None:
            return {"coef_u95": None, "u_cov": None, "u_k95": None, "errors": None}
        b = self.errors.budget()
        k95 = b.k95[np.isfinite(b.k95)]
        return {
            "coef_u95": [None if not np.isfinite(v) else float(v) for v in b.u95],
            "u_cov": float_list(self.errors.covariance()),
            "u_k95": float(k95.max()) if k95.size == b.k95.size else None,
            "errors": self.errors.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ModeFit:
        """The fit :meth:`to_dict` wrote (``basis`` and ``coef_se`` are derived, not read)."""
        boot = data.get("coef_boot_std")
        az = data.get("azimuth_index")
        deg = data.get("azimuth_deg")
        order = int(data["order"])
        return cls(
            order=order,
            coefficients=np.array(data["coefficients"], dtype=np.float64),
            hinge_r_over_R=float(data["hinge_r_over_R"]),
            r_over_R=np.array(data["r_over_R"], dtype=np.float64),
            flap_mm=np.array(data["flap_mm"], dtype=np.float64),
            residuals_mm=np.array(data["residuals_mm"], dtype=np.float64),
            rms_mm=float(data["rms_mm"]),
            dof=int(data["dof"]),
            cond=float(data["cond"]),
            coef_cov=np.array(data["coef_cov"], dtype=np.float64).reshape(order + 1, order + 1),
            weighted=bool(data["weighted"]),
            azimuth_index=None if az is None else int(az),
            azimuth_deg=None if deg is None else float(deg),
            coef_boot_std=None if boot is None else np.array(boot, dtype=np.float64),
            n_boot=int(data.get("n_boot", 0)),
            errors=None if data.get("errors") is None else Errors.from_dict(data["errors"]),
        )

    def coef_se(self) -> NDArray[np.float64]:
        """(p+1,) mm: the coefficients' standard errors, the square roots of coef_cov's diagonal."""
        return np.asarray(np.sqrt(np.maximum(np.diag(self.coef_cov), 0.0)), dtype=np.float64)


__all__ = ["ModeFit", "ModeFitFailure"]
