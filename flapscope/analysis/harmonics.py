"""Time law per marker: rotor harmonics fitted to the raw samples of all revolutions, and the spectrum.

METHOD.md step 8. In steady operation flap is periodic in the revolution, so its
frequencies are whole multiples of the rotor frequency and the fit

    h(psi) = a0 + sum_{k=1..K} (a_k cos k psi + b_k sin k psi)
           = a0 + sum_{k=1..K} A_k sin(k psi + phi_k)

is linear least squares, with A_k = hypot(a_k, b_k) and phi_k = atan2(a_k, b_k) (the
paper's sine form; phase in degrees, in (-180, 180]). psi is rotor azimuth,
azimuth0_deg + i * 360 / M, in the direction of rotation. With M samples a revolution,
K <= floor((M - 1) / 2) (8 for 18 azimuths): higher harmonics alias onto lower ones.
Standard errors come from the residual variance and (X^T X)^-1, propagated to amplitude
and phase to first order. Given the samples' revolutions (and the errors they share with
the flap table: the reference's scatter and the calibration's), a fit also carries its
uncertainty budget (:mod:`flapscope.uncertainty`): the scatter over revolutions by the
cluster-robust covariance (a revolution's own coning and 1/rev are shared by all its
samples, so s^2 (X'X)^-1 would understate the 1/rev's uncertainty several times), the
U95 of every component, each harmonic's noise floor (the amplitude noise alone would
exceed with 5 % probability) and whether it stands above it, and the law's order chosen
from the data: the highest harmonic above its noise floor.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.analysis.series import Series, Spectrum, amplitude_spectrum, marker_series  # re-exported
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapSamples, FlapTable
from flapscope.uncertainty import SCATTER, Errors, Part, amplitude_phase_errors, cluster_factor, noise_floor


@dataclass(frozen=True)
class Harmonic:
    """One harmonic k of a fit: h_k = a cos k psi + b sin k psi = A sin(k psi + phi).

    a_cos_mm, b_sin_mm, amplitude_mm (A >= 0), phase_deg (phi, in (-180, 180]), and their
    standard errors. phase_se_deg is 180 when the amplitude is zero (phase undefined).
    With a budget (None otherwise): each component's expanded uncertainty at 95 %
    (``*_u95_*``), dof (effective degrees of freedom of the (a, b) pair), noise_floor_mm
    (:func:`flapscope.uncertainty.noise_floor` of the pair's uncertainty: the amplitude
    noise alone exceeds 5 % of the time), significant (A above it; None when unknown) and
    dominant (the largest part of the pair's uncertainty).
    """

    k: int
    a_cos_mm: float
    b_sin_mm: float
    amplitude_mm: float
    phase_deg: float
    a_cos_se_mm: float
    b_sin_se_mm: float
    amplitude_se_mm: float
    phase_se_deg: float
    a_cos_u95_mm: float | None = None
    b_sin_u95_mm: float | None = None
    amplitude_u95_mm: float | None = None
    phase_u95_deg: float | None = None
    noise_floor_mm: float | None = None
    significant: bool | None = None
    dof: float | None = None
    dominant: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Harmonic:
        """The harmonic :meth:`to_dict` wrote (the budget's fields None when absent)."""

        def opt(key: str) -> float | None:
            v: Any = data.get(key)
            return None if v is None else float(v)

        sig, dom = data.get("significant"), data.get("dominant")
        f = [float(data[name]) for name in _HARMONIC_FLOATS]
        return cls(
            int(data["k"]),
            f[0],
            f[1],
            f[2],
            f[3],
            f[4],
            f[5],
            f[6],
            f[7],
            a_cos_u95_mm=opt("a_cos_u95_mm"),
            b_sin_u95_mm=opt("b_sin_u95_mm"),
            amplitude_u95_mm=opt("amplitude_u95_mm"),
            phase_u95_deg=opt("phase_u95_deg"),
            noise_floor_mm=opt("noise_floor_mm"),
            significant=None if sig is None else bool(sig),
            dof=opt("dof"),
            dominant=None if dom is None else str(dom),
        )


_HARMONIC_FLOATS = (
    "a_cos_mm", "b_sin_mm", "amplitude_mm", "phase_deg", "a_cos_se_mm", "b_sin_se_mm", "amplitude_se_mm",
    "phase_se_deg",
)  # fmt: skip


def amplitude_phase(a: float, b: float, cov: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """(A, phi deg, se A, se phi deg) of a cos x + b sin x = A sin(x + phi), given the (2, 2) covariance of (a, b).

    phi = atan2(a, b) in (-180, 180]; first-order error propagation; for A = 0 the phase
    is 0 with standard error 180 deg (undefined).
    """
    amp = float(np.hypot(a, b))
    phase = float(np.degrees(np.arctan2(a, b)))
    if phase <= -180.0:
        phase += 360.0
    va, vb, cab = float(cov[0, 0]), float(cov[1, 1]), float(cov[0, 1])
    if amp == 0.0:
        return 0.0, 0.0, float(np.sqrt(max(0.5 * (va + vb), 0.0))), 180.0
    var_amp = (a * a * va + b * b * vb + 2.0 * a * b * cab) / amp**2
    var_phase = (b * b * va + a * a * vb - 2.0 * a * b * cab) / amp**4
    phase_se = min(float(np.degrees(np.sqrt(max(var_phase, 0.0)))), 180.0)
    return amp, phase, float(np.sqrt(max(var_amp, 0.0))), phase_se


@dataclass(frozen=True)
class HarmonicFit:
    """A harmonic time law fitted to samples h(psi).

    offset_mm (a0) and its se; harmonics k = 1..K; rms_mm: RMS residual of the samples;
    n_samples (used), dof = n - (2K + 1); cond: condition number of the design matrix;
    marker_id when fitted to one marker's samples; n_rejected: samples dropped as gross
    outliers (see ``reject_k_sigma``). With a budget: errors (of offset, a_1, b_1, ...,
    a_K, b_K), offset_u95_mm, and order: the law's order chosen from the data, the highest
    k whose harmonic stands above its noise floor (0: none does; None without a budget).
    """

    offset_mm: float
    offset_se_mm: float
    harmonics: tuple[Harmonic, ...]
    rms_mm: float
    n_samples: int
    dof: int
    cond: float
    marker_id: int | None = None
    n_rejected: int = 0
    offset_u95_mm: float | None = None
    order: int | None = None
    errors: Errors | None = None

    def evaluate(self, psi_deg: ArrayLike, *, order: int | None = None) -> NDArray[np.float64]:
        """The law (mm) at azimuths psi_deg (any shape), harmonics up to ``order`` (None: all)."""
        p = np.radians(np.asarray(psi_deg, dtype=np.float64))
        out = np.full(p.shape, self.offset_mm)
        for h in self.harmonics:
            if order is not None and h.k > order:
                continue
            out = out + h.a_cos_mm * np.cos(h.k * p) + h.b_sin_mm * np.sin(h.k * p)
        return np.asarray(out, dtype=np.float64)

    def harmonic(self, k: int) -> Harmonic:
        """Harmonic k (KeyError if not fitted)."""
        for h in self.harmonics:
            if h.k == k:
                return h
        raise KeyError(f"harmonic {k} was not fitted (K = {len(self.harmonics)})")

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": "h = a0 + sum_k A_k sin(k psi + phi_k), psi rotor azimuth (deg)",
            "marker_id": self.marker_id,
            "offset_mm": self.offset_mm,
            "offset_se_mm": self.offset_se_mm,
            "harmonics": [h.to_dict() for h in self.harmonics],
            "rms_mm": self.rms_mm,
            "n_samples": self.n_samples,
            "n_rejected": self.n_rejected,
            "dof": self.dof,
            "cond": self.cond,
            "offset_u95_mm": self.offset_u95_mm,
            "order": self.order,
            "order_rule": None if self.order is None else ORDER_RULE,
            "errors": None if self.errors is None else self.errors.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HarmonicFit:
        """The fit :meth:`to_dict` wrote (``model`` and ``order_rule`` are descriptions, not read)."""
        mid = data.get("marker_id")
        ou, order, err = data.get("offset_u95_mm"), data.get("order"), data.get("errors")
        return cls(
            offset_mm=float(data["offset_mm"]),
            offset_se_mm=float(data["offset_se_mm"]),
            harmonics=tuple(Harmonic.from_dict(h) for h in data["harmonics"]),
            rms_mm=float(data["rms_mm"]),
            n_samples=int(data["n_samples"]),
            dof=int(data["dof"]),
            cond=float(data["cond"]),
            marker_id=None if mid is None else int(mid),
            n_rejected=int(data.get("n_rejected", 0)),
            offset_u95_mm=None if ou is None else float(ou),
            order=None if order is None else int(order),
            errors=None if err is None else Errors.from_dict(err),
        )


#: How a law's order is chosen (laws.json says so beside each order).
ORDER_RULE = (
    "the highest harmonic whose amplitude stands above its noise floor (the amplitude that noise alone "
    "exceeds with 5 % probability, from the harmonic's own uncertainty); every harmonic up to "
    "floor((M - 1) / 2) is fitted and kept"
)


def _finite(v: float) -> float | None:
    f = float(v)
    return f if np.isfinite(f) else None


def with_budget(fit: HarmonicFit, errors: Errors) -> HarmonicFit:
    """``fit`` with its uncertainty budget from the errors of (offset, a_1, b_1, ..., a_K, b_K)."""
    k_n = len(fit.harmonics)
    if errors.n != 2 * k_n + 1:
        raise ValueError(f"with_budget: errors of {errors.n} parameters, the fit has {2 * k_n + 1}")
    b = errors.budget()
    pairs = errors.select(np.arange(1, 2 * k_n + 1))
    a = np.array([h.a_cos_mm for h in fit.harmonics])
    bb = np.array([h.b_sin_mm for h in fit.harmonics])
    amp_err, ph_err = amplitude_phase_errors(a, bb, pairs)
    ab, pb = amp_err.budget(), ph_err.budget()
    out = []
    order = 0
    for i, h in enumerate(fit.harmonics):
        ia, ib = 1 + 2 * i, 2 + 2 * i
        sigma = float(np.sqrt(0.5 * (b.u[ia] ** 2 + b.u[ib] ** 2)))
        dof = float(min(b.dof[ia], b.dof[ib]))
        floor = float(noise_floor(sigma, dof))
        significant = None if not np.isfinite(floor) else bool(h.amplitude_mm > floor)
        if significant:
            order = h.k
        out.append(
            replace(
                h,
                a_cos_u95_mm=_finite(b.u95[ia]),
                b_sin_u95_mm=_finite(b.u95[ib]),
                amplitude_u95_mm=_finite(ab.u95[i]),
                phase_u95_deg=None if pb.u95[i] is None else _finite(min(float(pb.u95[i]), 180.0)),
                noise_floor_mm=_finite(floor),
                significant=significant,
                dof=_finite(dof),
                dominant=ab.dominant[i] or b.dominant[ia],
            )
        )
    unknown = any(h.significant is None for h in out)
    return replace(
        fit,
        harmonics=tuple(out),
        offset_u95_mm=_finite(b.u95[0]),
        order=None if unknown else order,
        errors=errors,
    )


def max_harmonic(azimuths_per_rev: int) -> int:
    """floor((M - 1) / 2): the highest harmonic M azimuths a revolution resolve without aliasing."""
    return (azimuths_per_rev - 1) // 2


def _design(psi_deg: NDArray[np.float64], k_n: int) -> NDArray[np.float64]:
    rad = np.radians(psi_deg)
    cols = [np.ones_like(rad)]
    for k in range(1, k_n + 1):
        cols += [np.cos(k * rad), np.sin(k * rad)]
    return np.column_stack(cols)


def fit_harmonics(
    psi_deg: ArrayLike,
    flap_mm: ArrayLike,
    *,
    azimuths_per_rev: int,
    n_harmonics: int | None = None,
    reject_k_sigma: float | None = None,
    cond_max: float = 1e8,
    min_dof: int = 1,
    revolution_column: ArrayLike | None = None,
    n_revolutions: int = 0,
    scatter_name: str = SCATTER,
    sample_errors: Errors | None = None,
) -> HarmonicFit:
    """Rotor harmonics k = 1..K fitted by linear least squares to (n,) samples at azimuths psi_deg.

    Budget (:func:`with_budget`): ``revolution_column`` (n,) int gives each sample's
    revolution as a column 0 .. ``n_revolutions`` - 1 of the type A part named
    ``scatter_name`` (cluster-robust over revolutions, dof the revolutions less one);
    ``sample_errors`` (n rows): what else the samples' errors share (the reference's
    scatter, the calibration's), carried through the fit. None: no budget.

    The samples may come from any number of revolutions, in any order, with gaps.
    n_harmonics: K (default :func:`max_harmonic`). reject_k_sigma: if given, samples whose
    residual from the fitted law exceeds that many robust sigmas (1.4826 MAD of the
    residuals) are dropped and the law refitted, until none is (at most 5 rounds). Use a
    generous k (4): gross outliers go, and the fit and its standard errors stay those of
    plain least squares (a 2-sigma cut would cost 26 % of the variance and bias the
    errors low, see :mod:`flapscope.rotor.stats`). Raises FitError ``aliased`` when
    K > floor((M - 1) / 2), ``too_few_points`` when there are fewer than 2K + 1 distinct
    azimuths or fewer than 2K + 1 + min_dof samples, ``ill_conditioned`` when the design
    matrix's condition number exceeds cond_max.
    """
    p_all = np.asarray(psi_deg, dtype=np.float64).ravel()
    h_all = np.asarray(flap_mm, dtype=np.float64).ravel()
    if p_all.shape != h_all.shape:
        raise ValueError(f"fit_harmonics: psi_deg {p_all.shape} and flap_mm {h_all.shape} differ in shape")
    if not (np.all(np.isfinite(p_all)) and np.all(np.isfinite(h_all))):
        raise ValueError("fit_harmonics: NaN or infinite input")
    kmax = max_harmonic(azimuths_per_rev)
    k_n = kmax if n_harmonics is None else int(n_harmonics)
    if k_n < 0 or k_n > kmax:
        raise FitError(
            "aliased",
            f"{k_n} harmonics asked; {azimuths_per_rev} azimuths a revolution resolve at most {kmax}",
        )
    n_par = 2 * k_n + 1
    keep = np.ones(p_all.size, dtype=np.bool_)
    rounds = 6 if reject_k_sigma is not None else 1
    for round_ in range(rounds):
        p, h = p_all[keep], h_all[keep]
        distinct = np.unique(np.round(np.mod(p, 360.0), 9)).size
        if distinct < n_par or p.size < n_par + min_dof:
            raise FitError(
                "too_few_points",
                f"{p.size} samples at {distinct} distinct azimuths; {k_n} harmonics need {n_par} azimuths "
                f"and {n_par + min_dof} samples",
            )
        x = _design(p, k_n)
        q, r = np.linalg.qr(x)
        sv = np.linalg.svd(r, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else float("inf")
        if not cond <= cond_max:
            raise FitError(
                "ill_conditioned", f"design matrix condition number {cond:.3g} exceeds {cond_max:.3g}"
            )
        coef = np.linalg.solve(r, q.T @ h)
        if reject_k_sigma is None:
            break
        res_all = h_all - _design(p_all, k_n) @ coef
        scale = 1.4826 * float(np.median(np.abs(res_all[keep] - np.median(res_all[keep]))))
        new_keep = np.abs(res_all) <= reject_k_sigma * scale if scale > 0.0 else keep
        # The last round keeps its own samples: the law, its residuals and its budget must be
        # of the same samples (a rejection that has not settled stops at the last fit made).
        if np.array_equal(new_keep, keep) or round_ == rounds - 1:
            break
        keep = new_keep
    resid = h - x @ coef
    dof = int(p.size - n_par)
    s2 = float(resid @ resid) / max(dof, 1)
    r_inv = np.linalg.inv(r)
    cov = s2 * (r_inv @ r_inv.T)
    errors = None
    if revolution_column is not None:
        influence = r_inv @ q.T
        cols = np.asarray(revolution_column, dtype=np.int64).ravel()[keep]
        factor, g_dof = cluster_factor(influence, resid, cols, n_revolutions)
        part = Part.type_a(scatter_name, factor, g_dof, g_dof < 1.0)
        errors = Errors(n_par, (part,))
        if sample_errors is not None:
            errors = errors.add(sample_errors.select(keep).linear(influence))
    harmonics = []
    for k in range(1, k_n + 1):
        i = 2 * k - 1
        a, b = float(coef[i]), float(coef[i + 1])
        amp, ph, amp_se, ph_se = amplitude_phase(a, b, cov[i : i + 2, i : i + 2])
        harmonics.append(
            Harmonic(
                k=k,
                a_cos_mm=a,
                b_sin_mm=b,
                amplitude_mm=amp,
                phase_deg=ph,
                a_cos_se_mm=float(np.sqrt(cov[i, i])),
                b_sin_se_mm=float(np.sqrt(cov[i + 1, i + 1])),
                amplitude_se_mm=amp_se,
                phase_se_deg=ph_se,
            )
        )
    fit = HarmonicFit(
        offset_mm=float(coef[0]),
        offset_se_mm=float(np.sqrt(cov[0, 0])),
        harmonics=tuple(harmonics),
        rms_mm=float(np.sqrt(np.mean(resid**2))),
        n_samples=int(p.size),
        dof=dof,
        cond=cond,
        n_rejected=int(p_all.size - p.size),
    )
    return fit if errors is None else with_budget(fit, errors)


def fit_marker_law(
    samples: FlapSamples,
    marker_id: int,
    *,
    azimuths_per_rev: int,
    azimuth0_deg: float = 0.0,
    n_harmonics: int | None = None,
    reject_k_sigma: float | None = 4.0,
    only_used: bool = False,
    table: FlapTable | None = None,
) -> HarmonicFit:
    """:func:`fit_harmonics` on one marker's raw samples of all revolutions.

    By default every sample is used, with gross outliers (beyond ``reject_k_sigma`` = 4
    robust sigmas of the fitted law) dropped. ``only_used`` restricts the fit to the
    samples the flap table's 2-sigma rejection kept, as the paper's averaged data; its
    standard errors are then about 30 % too small (the kept residuals are trimmed).

    ``table``: the flap table the samples belong to, with its errors: the fit then has
    its budget (:func:`with_budget`), its scatter part the table's (the same revolution
    columns) and each sample sharing its row's reference and calibration parts.
    """
    sel = samples.marker_id == marker_id
    if only_used:
        sel &= samples.used
    psi = azimuth0_deg + samples.azimuth_index[sel] * (360.0 / azimuths_per_rev)
    budget: dict[str, Any] = {}
    if table is not None and table.errors is not None:
        budget = _budget_inputs(samples, sel, table)
    fit = fit_harmonics(
        psi,
        samples.flap_mm[sel],
        azimuths_per_rev=azimuths_per_rev,
        n_harmonics=n_harmonics,
        reject_k_sigma=reject_k_sigma,
        **budget,
    )
    return replace(fit, marker_id=int(marker_id))


def _budget_inputs(samples: FlapSamples, sel: NDArray[np.bool_], table: FlapTable) -> dict[str, Any]:
    """fit_harmonics' budget arguments for the samples ``sel`` of ``table``'s session."""
    assert table.errors is not None
    scatter = [p for p in table.errors.parts if p.source == SCATTER]
    revs = np.unique(samples.revolution)
    rows = {
        (int(a), int(m)): i for i, (a, m) in enumerate(zip(table.azimuth_index, table.marker_id, strict=True))
    }
    idx = np.array(
        [
            rows[(int(a), int(m))]
            for a, m in zip(samples.azimuth_index[sel], samples.marker_id[sel], strict=True)
        ],
        dtype=np.int64,
    )
    shared = Errors(table.errors.n, tuple(p for p in table.errors.parts if p.source != SCATTER))
    return {
        "revolution_column": np.searchsorted(revs, samples.revolution[sel]),
        "n_revolutions": int(revs.size),
        # The law's own scatter (cluster-robust over the same revolutions) under a name of its own:
        # its columns are the revolutions only, the table's also hold pooled ones.
        "scatter_name": (scatter[0].name if scatter else SCATTER) + ":law",
        "sample_errors": shared.select(idx),
    }


__all__ = [
    "ORDER_RULE",
    "Harmonic",
    "HarmonicFit",
    "Series",
    "Spectrum",
    "amplitude_phase",
    "amplitude_spectrum",
    "fit_harmonics",
    "fit_marker_law",
    "marker_series",
    "max_harmonic",
    "with_budget",
]
