"""Flap mode per azimuth: a polynomial in r/R through zero flap at the hinge, by one KKT system.

METHOD.md step 7 and the paper's section 2.1: h(x) = sum_k a_k x^k, k = 0..p, with
x = r / R (dimensionless; R the tip radius) and a_k in mm, constrained to h(x_h) = 0 at
the hinge x_h = r_hinge / R. (In millimetres of r the coefficients are a_k / R^k.) The
paper solves the Lagrange conditions by Newton iteration; they are linear, so the fit is
the exact solution of one KKT system

    [ A^T W A   c ] [ a      ]   [ A^T W h ]
    [ c^T       0 ] [ lambda ] = [ 0       ]

with A the (n, p+1) Vandermonde matrix of x, W the weights (1/sigma^2, or 1) and c the
Vandermonde row of x_h. Columns are scaled to unit norm before solving and the scaled
system's condition number is checked. Order 4 is the paper's choice (3 too stiff, 5
unstable between repeats); it is a parameter. The system is solved in its augmented
form (see ``_solve_kkt``), so rounding grows with the condition number of A, not its
square: about 3e3 for order 4 at the paper's radii.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.analysis.mode_fit import ModeFit, ModeFitFailure  # re-exported
from flapscope.formats.tables import Column, Row, expand_columns
from flapscope.rotor.flap import FlapSamples, FlapTable
from flapscope.uncertainty import Errors

#: The stations (r/R) modes.csv gives the fitted flap at, with its U95.
DEFAULT_STATIONS: tuple[float, ...] = (0.3, 0.5, 0.7, 0.9)


def mode_operator(
    r_over_R: ArrayLike, *, hinge_r_over_R: float, order: int, sigma_mm: ArrayLike | None = None
) -> NDArray[np.float64]:
    """(p+1, n) S with coefficients = S flaps: the constrained fit is linear in the flaps.

    S = M A' W, M the top-left block of the normal KKT matrix's inverse (A the Vandermonde
    matrix of x, W the weights); the same fit as :func:`fit_mode` (which solves its
    augmented form for the coefficients themselves).
    """
    x = np.asarray(r_over_R, dtype=np.float64).ravel()
    w = np.ones_like(x) if sigma_mm is None else 1.0 / np.asarray(sigma_mm, dtype=np.float64).ravel() ** 2
    _, m, _ = _solve_kkt(x, np.zeros_like(x), w, order, hinge_r_over_R)
    a_mat = np.vander(x, order + 1, increasing=True)
    return np.asarray(m @ (a_mat * w[:, None]).T, dtype=np.float64)


def _solve_kkt(
    x: NDArray[np.float64], h: NDArray[np.float64], w: NDArray[np.float64], order: int, x_h: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """(a (p+1,), M (p+1, p+1) = top-left block of the normal KKT inverse, cond) for weights w.

    The coefficients come from the augmented form of the same KKT conditions, with the
    weighted residual alpha rho = W^1/2 (h - A a) as an unknown:

        [ alpha I    W^1/2 A   0  ] [ rho            ]   [ W^1/2 h ]
        [ A^T W^1/2  0        -c  ] [ a              ] = [ 0       ]
        [ 0         -c^T       0  ] [ lambda / alpha ]   [ 0       ]

    (A column-scaled to unit norms, alpha its smallest singular value over sqrt 2), whose
    condition number is about that of A, not its square; the covariance block M comes
    from the (small) normal form.
    """
    a_mat = np.vander(x, order + 1, increasing=True)
    c = np.vander(np.array([x_h]), order + 1, increasing=True)[0]
    sw = np.sqrt(w)
    a_w = a_mat * sw[:, None]
    norms = np.linalg.norm(a_w, axis=0)
    if np.any(norms == 0.0):
        raise ModeFitFailure("too_few_points", "a polynomial term has no weight in the data")
    s = 1.0 / norms
    a_s = a_w * s
    c_s = c * s
    c_s = c_s / float(np.linalg.norm(c_s))
    n_pts, n = x.size, order + 1
    # Bjorck's scaling of the residual block, alpha = sigma_min / sqrt(2), brings the
    # augmented system's condition number down to about that of the scaled A.
    alpha = float(np.linalg.svd(a_s, compute_uv=False)[-1]) / np.sqrt(2.0)
    if not alpha > 0.0:
        raise ModeFitFailure("ill_conditioned", "the polynomial terms are linearly dependent at these radii")
    big = np.zeros((n_pts + n + 1, n_pts + n + 1))
    big[:n_pts, :n_pts] = alpha * np.eye(n_pts)
    big[:n_pts, n_pts : n_pts + n] = a_s
    big[n_pts : n_pts + n, :n_pts] = a_s.T
    big[n_pts : n_pts + n, -1] = -c_s
    big[-1, n_pts : n_pts + n] = -c_s
    cond = float(np.linalg.cond(big))
    if not np.isfinite(cond):
        raise ModeFitFailure("ill_conditioned", "the KKT matrix is singular")
    sol = np.linalg.solve(big, np.concatenate([h * sw, np.zeros(n + 1)]))
    normal = np.zeros((n + 1, n + 1))
    normal[:n, :n] = a_s.T @ a_s
    normal[:n, n] = c_s
    normal[n, :n] = c_s
    inv = np.linalg.inv(normal)[:n, :n]
    coef = np.asarray(sol[n_pts : n_pts + n] * s, dtype=np.float64)
    return coef, np.asarray(inv * np.outer(s, s), dtype=np.float64), cond


def fit_mode(
    r_over_R: ArrayLike,
    flap_mm: ArrayLike,
    *,
    hinge_r_over_R: float,
    order: int = 4,
    sigma_mm: ArrayLike | None = None,
    cond_max: float = 1e12,
    min_dof: int = 1,
    errors: Errors | None = None,
) -> ModeFit:
    """The constrained polynomial flap mode through (n,) flaps (mm) at (n,) r/R values.

    ``errors``: the flaps' errors (n rows), carried to the coefficients' (:attr:`ModeFit.errors`).

    sigma_mm: (n,) standard errors for weights 1/sigma^2 (None: unweighted). Raises
    ModeFitFailure ``too_few_points`` unless there are at least ``order + min_dof``
    distinct r/R values away from the hinge (``order`` free coefficients once the hinge
    constraint fixes one, plus ``min_dof`` residual degrees of freedom for an RMS),
    ``bad_weights`` for non-positive sigmas, ``ill_conditioned`` when the scaled KKT
    matrix's condition number exceeds ``cond_max``.
    """
    x = np.asarray(r_over_R, dtype=np.float64).ravel()
    h = np.asarray(flap_mm, dtype=np.float64).ravel()
    if x.shape != h.shape:
        raise ValueError(f"fit_mode: r_over_R {x.shape} and flap_mm {h.shape} differ in shape")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(h))):
        raise ValueError("fit_mode: NaN or infinite input")
    if order < 1:
        raise ValueError(f"fit_mode: order must be >= 1, got {order}")
    distinct = np.unique(np.round(x[np.abs(x - hinge_r_over_R) > 1e-9], 12)).size
    if distinct < order + min_dof:
        raise ModeFitFailure(
            "too_few_points",
            f"{distinct} distinct radii away from the hinge; an order-{order} mode needs "
            f"{order + min_dof} ({order} free coefficients + {min_dof} residual dof)",
        )
    weighted = sigma_mm is not None
    if sigma_mm is not None:
        sig = np.asarray(sigma_mm, dtype=np.float64).ravel()
        if sig.shape != x.shape or not np.all(np.isfinite(sig)) or np.any(sig <= 0.0):
            raise ModeFitFailure("bad_weights", "sigma_mm must be finite, positive and one per point")
        w = 1.0 / sig**2
    else:
        w = np.ones_like(x)
    coef, m, cond = _solve_kkt(x, h, w, order, hinge_r_over_R)
    if cond > cond_max:
        raise ModeFitFailure("ill_conditioned", f"KKT condition number {cond:.3g} exceeds {cond_max:.3g}")
    resid = h - np.polynomial.polynomial.polyval(x, coef)
    dof = int(x.size - order)
    cov = m if weighted else m * float(np.sum(resid**2)) / max(dof, 1)
    coef_errors = None
    if errors is not None:
        if errors.n != x.size:
            raise ValueError(f"fit_mode: errors for {errors.n} flaps, {x.size} given")
        coef_errors = errors.linear(m @ (np.vander(x, order + 1, increasing=True) * w[:, None]).T)
    return ModeFit(
        order=order,
        coefficients=coef,
        hinge_r_over_R=float(hinge_r_over_R),
        r_over_R=x,
        flap_mm=h,
        residuals_mm=resid,
        rms_mm=float(np.sqrt(np.mean(resid**2))),
        dof=dof,
        cond=cond,
        coef_cov=0.5 * (cov + cov.T),
        weighted=weighted,
        errors=coef_errors,
    )


def _clipped_means(
    values: NDArray[np.float64], weights: NDArray[np.float64], *, k_sigma: float, max_iter: int | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per (replicate, marker), :func:`~flapscope.rotor.stats.sigma_clip`'s mean of a weighted multiset.

    values: (R, N) one sample per revolution and marker; weights: (B, R, N) how many times
    each replicate drew each (0 where absent). Returns (means (B, N), kept counts (B, N)).
    The same rule as sigma_clip: ddof-1 std, passes until no change or ``max_iter``,
    no pass on fewer than 3 samples, none that would leave fewer than 2.
    """
    w = weights.copy()
    v = values[None, :, :]
    limit = values.shape[0] if max_iter is None else max_iter
    for _ in range(limit):
        n = w.sum(axis=1)
        mean = (w * v).sum(axis=1) / np.maximum(n, 1.0)
        var = (w * (v - mean[:, None, :]) ** 2).sum(axis=1) / np.maximum(n - 1.0, 1.0)
        thr = k_sigma * np.sqrt(var)
        new = np.where(np.abs(v - mean[:, None, :]) <= thr[:, None, :], w, 0.0)
        ok = (n >= 3.0) & (new.sum(axis=1) >= 2.0) & (var > 0.0)
        new = np.where(ok[:, None, :], new, w)
        if np.array_equal(new, w):
            break
        w = new
    n = w.sum(axis=1)
    return (w * v).sum(axis=1) / np.maximum(n, 1.0), n


def bootstrap_mode(
    samples: FlapSamples,
    *,
    tip_radius_mm: float,
    hinge_r_over_R: float,
    order: int = 4,
    n_boot: int = 200,
    seed: int = 0,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
    min_dof: int = 1,
) -> tuple[NDArray[np.float64], int]:
    """The coefficients' scatter over revolutions: (std (p+1,), replicates that fitted).

    samples: ONE azimuth's flap samples, all of them (``used`` is ignored: each replicate
    redoes the flap table's k-sigma rejection, ``k_sigma`` and ``max_iter`` as
    :func:`~flapscope.rotor.flap.compute_flap`, so that the scatter is that of the whole
    estimator). Each replicate draws the revolutions with replacement (numpy
    default_rng(seed)), takes each marker's clipped mean over the drawn revolutions and
    refits (unweighted) at the markers' mean r/R. Replicates that cannot fit (a marker
    lost) are skipped; ModeFitFailure ``too_few_points`` when fewer than half of
    ``n_boot`` (or fewer than 2) fit.
    """
    if len(samples) == 0 or np.unique(samples.azimuth_index).size != 1:
        raise ValueError("bootstrap_mode: needs the samples of exactly one azimuth")
    revs, r_idx = np.unique(samples.revolution, return_inverse=True)
    mids, m_idx = np.unique(samples.marker_id, return_inverse=True)
    total = np.zeros((revs.size, mids.size))
    count = np.zeros((revs.size, mids.size))
    np.add.at(total, (r_idx, m_idx), samples.flap_mm)
    np.add.at(count, (r_idx, m_idx), 1.0)
    values = total / np.maximum(count, 1.0)  # a repeated (revolution, marker) counts once, averaged
    present = (count > 0.0).astype(np.float64)
    x = np.array([samples.r_mm[m_idx == j].mean() for j in range(mids.size)]) / tip_radius_mm
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(revs.size, np.full(revs.size, 1.0 / revs.size), size=n_boot).astype(np.float64)
    means, n_kept = _clipped_means(
        values, draws[:, :, None] * present[None, :, :], k_sigma=k_sigma, max_iter=max_iter
    )
    # The unweighted fit is linear in the flaps, and whether it can be made at all depends on
    # the radii only: the replicates that kept the same markers share one operator (most keep
    # them all), checked by fit_mode on the first of them.
    have = n_kept > 0.0
    patterns, which = np.unique(have, axis=0, return_inverse=True)
    coefs: list[NDArray[np.float64]] = []
    for k, pattern in enumerate(patterns):
        rows = np.flatnonzero(which.ravel() == k)
        try:
            fit_mode(
                x[pattern],
                means[rows[0], pattern],
                hinge_r_over_R=hinge_r_over_R,
                order=order,
                min_dof=min_dof,
            )
        except ModeFitFailure:
            continue
        op = mode_operator(x[pattern], hinge_r_over_R=hinge_r_over_R, order=order)
        coefs.extend(means[np.ix_(rows, np.flatnonzero(pattern))] @ op.T)
    if len(coefs) < max(2, n_boot // 2):
        raise ModeFitFailure(
            "too_few_points", f"only {len(coefs)} of {n_boot} bootstrap replicates could be fitted"
        )
    return np.asarray(np.std(np.array(coefs), axis=0, ddof=1), dtype=np.float64), len(coefs)


DEFAULT_ORDER = 4


def _finite(v: float) -> float | None:
    f = float(v)
    return f if np.isfinite(f) else None


@dataclass(frozen=True)
class ModeSet:
    """Mode fits of every azimuth of a session; failures: azimuth index -> reason.

    order: the polynomial order asked for (every fit has it). Its table is modes.csv,
    one row per fitted azimuth, one coefficient column per k = 0..order.
    """

    KIND: ClassVar[str] = "modes"
    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("azimuth_index", "", "the azimuth trigger's index i"),
        Column("azimuth_deg", "deg", "psi = azimuth0_deg + i * 360 / azimuths_per_rev"),
        Column("order", "", "the polynomial's order P"),
        Column(
            "a{k}_mm", "mm", "coefficient a_k of flap(x) = sum_k a_k x^k, x = r/R; one column per k = 0..P"
        ),
        Column(
            "a{k}_std_mm",
            "mm",
            "a_k's scatter over bootstrap resamples of the revolutions; empty without a bootstrap",
        ),
        Column("hinge_r_over_R", "1", "x_h = hinge offset / R, where flap(x_h) = 0 exactly"),
        Column("rms_mm", "mm", "RMS residual of the fit (unweighted)"),
        Column("n_markers", "", "markers (points) fitted"),
        Column("cond", "1", "condition number of the scaled KKT system"),
        Column("a{k}_se_mm", "mm", "a_k's standard error from the fit's covariance"),
        Column("dof", "", "residual degrees of freedom, n_markers - P"),
        Column("n_boot", "", "bootstrap resamples that fitted (0: none)"),
        Column(
            "a{k}_u95_mm",
            "mm",
            "a_k's expanded uncertainty at 95 %: the flaps' (scatter over the revolutions, the reference's "
            "and the calibration's, correlations between markers included) through the fit; empty when "
            "unknown",
        ),
    )
    #: The station columns, after the coefficients' (one pair per station, k = 100 r/R).
    STATION_COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column(
            "flap_r{k}_mm",
            "mm",
            "the fitted flap at r/R = k/100 (stations k = 30, 50, 70, 90): what an engineer reads off the mode",
        ),
        Column("flap_r{k}_u95_mm", "mm", "its expanded uncertainty at 95 %; empty when unknown"),
    )

    fits: tuple[ModeFit, ...]
    failures: Mapping[int, str] = field(default_factory=dict)
    order: int = DEFAULT_ORDER
    stations: tuple[float, ...] = DEFAULT_STATIONS

    def station_keys(self) -> list[int]:
        return [round(100.0 * x) for x in self.stations]

    def columns(self) -> tuple[Column, ...]:
        return (
            *expand_columns(self.COLUMNS, range(self.order + 1)),
            *expand_columns(self.STATION_COLUMNS, self.station_keys()),
        )

    def rows(self) -> list[Row]:
        """modes.csv: one row per fitted azimuth, keys in the columns' order."""
        names = [c.name for c in self.columns()]
        out: list[Row] = []
        for f in self.fits:
            cells: Row = {
                "azimuth_index": f.azimuth_index,
                "azimuth_deg": f.azimuth_deg,
                "order": f.order,
                "hinge_r_over_R": f.hinge_r_over_R,
                "rms_mm": f.rms_mm,
                "n_markers": int(f.r_over_R.size),
                "cond": f.cond,
                "dof": f.dof,
                "n_boot": f.n_boot,
            }
            se, boot = f.coef_se(), f.coef_boot_std
            cb = f.coef_budget()
            for k in range(self.order + 1):
                have = k <= f.order
                cells[f"a{k}_mm"] = float(f.coefficients[k]) if have else None
                cells[f"a{k}_std_mm"] = float(boot[k]) if have and boot is not None else None
                cells[f"a{k}_se_mm"] = float(se[k]) if have else None
                cells[f"a{k}_u95_mm"] = _finite(cb.u95[k]) if have and cb is not None else None
            values = f.evaluate(np.array(self.stations))
            st = f.station_errors(self.stations)
            sb = None if st is None else st.budget()
            for i, key in enumerate(self.station_keys()):
                cells[f"flap_r{key}_mm"] = float(values[i])
                cells[f"flap_r{key}_u95_mm"] = None if sb is None else _finite(sb.u95[i])
            out.append({n: cells[n] for n in names})
        return out

    def at(self, azimuth_index: int) -> ModeFit:
        """The fit of one azimuth index (KeyError if it has none)."""
        for f in self.fits:
            if f.azimuth_index == azimuth_index:
                return f
        raise KeyError(
            f"no mode fit at azimuth index {azimuth_index}: {self.failures.get(azimuth_index, 'no data')}"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "fits": [f.to_dict() for f in self.fits],
            "failures": [{"azimuth_index": int(a), "reason": r} for a, r in sorted(self.failures.items())],
            "order": self.order,
            "stations": list(self.stations),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ModeSet:
        """The set :meth:`to_dict` wrote (without ``order``: the fits', or 4)."""
        fits = tuple(ModeFit.from_dict(f) for f in data["fits"])
        order = data.get("order")
        stations = data.get("stations")
        return cls(
            fits=fits,
            failures={int(f["azimuth_index"]): str(f["reason"]) for f in data.get("failures", [])},
            order=int(order) if order is not None else max((f.order for f in fits), default=DEFAULT_ORDER),
            stations=DEFAULT_STATIONS if stations is None else tuple(float(x) for x in stations),
        )


def fit_modes(
    table: FlapTable,
    *,
    hinge_offset_mm: float,
    order: int = 4,
    weighted: bool = False,
    samples: FlapSamples | None = None,
    n_boot: int = 200,
    seed: int = 0,
    k_sigma: float = 2.0,
    max_iter: int | None = 1,
    cond_max: float = 1e12,
    min_dof: int = 1,
) -> ModeSet:
    """A mode fit per azimuth index of a flap table; an azimuth that cannot fit goes to failures.

    weighted: weights 1/flap_se_mm^2 from the table. samples: the session's flap samples,
    for the bootstrap over revolutions (``n_boot`` resamples, ``seed``; ``k_sigma`` and
    ``max_iter`` must be those the table was made with); None or ``n_boot=0`` skips it.
    """
    x_h = hinge_offset_mm / table.tip_radius_mm
    fits: list[ModeFit] = []
    failures: dict[int, str] = {}
    for az in np.unique(table.azimuth_index):
        t = table.at_azimuth(int(az))
        try:
            fit = fit_mode(
                t.r_over_R,
                t.flap_mm,
                hinge_r_over_R=x_h,
                order=order,
                sigma_mm=t.flap_se_mm if weighted else None,
                cond_max=cond_max,
                min_dof=min_dof,
                errors=t.uncertainty(),
            )
            boot_std, n_ok = None, 0
            if samples is not None and n_boot > 0:
                boot_std, n_ok = bootstrap_mode(
                    samples.select(samples.azimuth_index == az),
                    tip_radius_mm=table.tip_radius_mm,
                    hinge_r_over_R=x_h,
                    order=order,
                    n_boot=n_boot,
                    seed=seed + int(az),
                    k_sigma=k_sigma,
                    max_iter=max_iter,
                    min_dof=min_dof,
                )
        except ModeFitFailure as exc:
            failures[int(az)] = str(exc)
            continue
        fits.append(
            replace(
                fit,
                azimuth_index=int(az),
                azimuth_deg=float(t.azimuth_deg[0]),
                coef_boot_std=boot_std,
                n_boot=n_ok,
            )
        )
    return ModeSet(fits=tuple(fits), failures=failures, order=order)


__all__ = [
    "DEFAULT_ORDER",
    "DEFAULT_STATIONS",
    "ModeFit",
    "ModeFitFailure",
    "ModeSet",
    "bootstrap_mode",
    "fit_mode",
    "fit_modes",
    "mode_operator",
]
