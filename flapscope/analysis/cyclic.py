"""Cyclic-pitch deltas: flap minus the 0-cyclic session's, azimuth by azimuth, and their 1/rev sine.

METHOD.md step 9 and the paper's equations 17-18: at one rotor speed, collective and
collective approach, delta(psi) = h_cyclic(psi) - h_0(psi), per marker or at a chosen r/R
(the paper's 0.7 R, through each session's mode fit), then

    delta(psi) = d0 sin(psi + d2) + d3

with d1 fixed to 1/rev (so the fit is linear: alpha sin psi + beta cos psi + d3, with
d0 = hypot(alpha, beta) >= 0 and d2 = atan2(beta, alpha)). psi is rotor azimuth in the
direction of rotation (the paper writes d1 i with i the azimuth index; with psi the
phase refers to rotor azimuth rather than to index 0).

Deltas and fits carry their errors (:mod:`flapscope.uncertainty`): each session's flap
errors through the same linear steps (the mode fit's value at r/R, the difference, the
3-point average, the sine fit). The two sessions share their reference and calibration,
so those parts subtract before they are squared: what moves both sessions alike cancels.
Each session's own scatter over its revolutions stays, correlated across azimuths (a
revolution's coning or 1/rev moves every azimuth of it), which the sine fit's U95 counts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flapscope.analysis.harmonics import amplitude_phase
from flapscope.analysis.modes import ModeFitFailure, fit_mode
from flapscope.analysis.paper_law import moving_average_3
from flapscope.rotor._util import float_list, int_list
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import FlapTable
from flapscope.uncertainty import Errors, amplitude_phase_errors, noise_floor

if TYPE_CHECKING:
    from flapscope.formats.models import Session


@dataclass(frozen=True)
class SessionDescriptor:
    """What pairs sessions: the state of the rotor. approach is ``up``, ``down`` or None."""

    label: str
    rotor_speed_rpm: float
    collective_deg: float
    cyclic_deg: float
    approach: str | None = None

    @classmethod
    def from_session(cls, session: Session) -> SessionDescriptor:
        """The descriptor of a session.json's state."""
        return cls(
            label=session.label,
            rotor_speed_rpm=float(session.rotor_speed_rpm),
            collective_deg=float(session.collective_deg),
            cyclic_deg=float(session.cyclic_deg),
            approach=session.collective_approach,
        )

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class CyclicPair:
    """A cyclic session and its 0-cyclic base of the same speed, collective and approach."""

    label: str
    base_label: str
    cyclic_deg: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class CyclicPairing:
    """The pairs found, and the cyclic sessions left unpaired with the reason."""

    pairs: tuple[CyclicPair, ...]
    unpaired: tuple[tuple[str, str], ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "pairs": [p.to_dict() for p in self.pairs],
            "unpaired": [{"label": lab, "reason": why} for lab, why in self.unpaired],
        }


def pair_cyclic_sessions(
    sessions: Sequence[SessionDescriptor],
    *,
    rpm_tol: float = 0.5,
    collective_tol_deg: float = 1e-6,
    cyclic_zero_tol_deg: float = 1e-9,
    match_approach: bool = True,
) -> CyclicPairing:
    """Each session with non-zero cyclic paired with THE 0-cyclic session of its state.

    Same state: rotor speed within ``rpm_tol``, collective within ``collective_tol_deg``,
    and (with ``match_approach``) the same collective approach, None matching only None.
    A cyclic session with no such base, or with more than one, is unpaired with the
    reason. Pairs come in the order of ``sessions``.
    """
    bases = [s for s in sessions if abs(s.cyclic_deg) <= cyclic_zero_tol_deg]
    pairs: list[CyclicPair] = []
    unpaired: list[tuple[str, str]] = []
    for s in sessions:
        if abs(s.cyclic_deg) <= cyclic_zero_tol_deg:
            continue
        found = [
            b
            for b in bases
            if abs(b.rotor_speed_rpm - s.rotor_speed_rpm) <= rpm_tol
            and abs(b.collective_deg - s.collective_deg) <= collective_tol_deg
            and (not match_approach or b.approach == s.approach)
        ]
        state = f"{s.rotor_speed_rpm:g} r/min, collective {s.collective_deg:g} deg" + (
            f" ({s.approach})" if match_approach and s.approach else ""
        )
        if not found:
            unpaired.append((s.label, f"no 0-cyclic session at {state}"))
        elif len(found) > 1:
            unpaired.append(
                (s.label, f"{len(found)} 0-cyclic sessions at {state}: {[b.label for b in found]}")
            )
        else:
            pairs.append(CyclicPair(s.label, found[0].label, float(s.cyclic_deg)))
    return CyclicPairing(tuple(pairs), tuple(unpaired))


@dataclass(frozen=True)
class DeltaSeries:
    """Flap delta per azimuth: (A,) arrays azimuth_index, azimuth_deg, delta_mm, delta_se_mm.

    marker_id for a per-marker series, r_over_R for one at a radius (through mode fits).
    errors: the deltas' errors (None when the flaps had none); :meth:`u95` their U95.
    """

    azimuth_index: NDArray[np.int64]
    azimuth_deg: NDArray[np.float64]
    delta_mm: NDArray[np.float64]
    delta_se_mm: NDArray[np.float64]
    marker_id: int | None = None
    r_over_R: float | None = None
    errors: Errors | None = None

    def u95(self) -> NDArray[np.float64]:
        """(A,) each delta's expanded uncertainty at 95 % (NaN unknown or without errors)."""
        if self.errors is None:
            return np.full(self.delta_mm.size, np.nan)
        return self.errors.budget().u95

    def to_dict(self) -> dict[str, Any]:
        return {
            "marker_id": self.marker_id,
            "r_over_R": self.r_over_R,
            "azimuth_index": int_list(self.azimuth_index),
            "azimuth_deg": float_list(self.azimuth_deg),
            "delta_mm": float_list(self.delta_mm),
            "delta_se_mm": float_list(self.delta_se_mm),
            "delta_u95_mm": [None if not np.isfinite(v) else float(v) for v in self.u95()],
            "errors": None if self.errors is None else self.errors.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DeltaSeries:
        """The series :meth:`to_dict` wrote."""
        mid, x = data.get("marker_id"), data.get("r_over_R")
        return cls(
            azimuth_index=np.array(data["azimuth_index"], dtype=np.int64),
            azimuth_deg=np.array(data["azimuth_deg"], dtype=np.float64),
            delta_mm=np.array(data["delta_mm"], dtype=np.float64),
            delta_se_mm=np.array(data["delta_se_mm"], dtype=np.float64),
            marker_id=None if mid is None else int(mid),
            r_over_R=None if x is None else float(x),
            errors=None if data.get("errors") is None else Errors.from_dict(data["errors"]),
        )


def _smooth(
    values: NDArray[np.float64], az: NDArray[np.int64], azimuths_per_rev: int | None
) -> NDArray[np.float64]:
    if azimuths_per_rev is None:
        return values
    if az.tolist() != list(range(azimuths_per_rev)):
        raise FitError("incomplete_series", "the 3-point average needs every azimuth index of a revolution")
    return moving_average_3(values)


def _smooth_errors(errors: Errors | None, azimuths_per_rev: int | None) -> Errors | None:
    """The errors through the circular 3-point average (which :func:`_smooth` checked applies)."""
    if errors is None or azimuths_per_rev is None:
        return errors
    n = errors.n
    w = (np.eye(n) + np.roll(np.eye(n), 1, axis=1) + np.roll(np.eye(n), -1, axis=1)) / 3.0
    return errors.linear(w)


def _difference(a: Errors | None, b: Errors | None) -> Errors | None:
    return None if a is None or b is None else a.add(b, sign=-1.0)


def cyclic_delta_per_marker(
    cyclic: FlapTable, base: FlapTable, *, smooth_azimuths_per_rev: int | None = None
) -> dict[int, DeltaSeries]:
    """Per marker id, cyclic flap minus base flap at the azimuths both sessions have.

    delta_se_mm = hypot of the two rows' flap_se_mm. ``smooth_azimuths_per_rev`` = M
    applies the paper's circular 3-point average over azimuth to each session's series
    first (then every azimuth index 0..M-1 must be present; the 1/rev delta is scaled by
    0.96 at M = 18); None (default) does not.
    """
    out: dict[int, DeltaSeries] = {}
    for mid in np.intersect1d(cyclic.marker_id, base.marker_id):
        c = cyclic.at_marker(int(mid))
        b = base.at_marker(int(mid))
        common, ic, ib = np.intersect1d(c.azimuth_index, b.azimuth_index, return_indices=True)
        if common.size == 0:
            continue
        hc = _smooth(c.flap_mm[ic], common, smooth_azimuths_per_rev)
        hb = _smooth(b.flap_mm[ib], common, smooth_azimuths_per_rev)
        ec = _smooth_errors(c.uncertainty().select(ic), smooth_azimuths_per_rev)
        eb = _smooth_errors(b.uncertainty().select(ib), smooth_azimuths_per_rev)
        out[int(mid)] = DeltaSeries(
            azimuth_index=common.astype(np.int64),
            azimuth_deg=c.azimuth_deg[ic],
            delta_mm=hc - hb,
            delta_se_mm=np.hypot(c.flap_se_mm[ic], b.flap_se_mm[ib]),
            marker_id=int(mid),
            errors=_difference(ec, eb),
        )
    if not out:
        raise FitError("too_few_points", "the two sessions share no marker and azimuth")
    return out


def flap_at_radius(
    table: FlapTable, *, r_over_R: float, hinge_offset_mm: float, order: int = 4
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(azimuth_index, azimuth_deg, flap_mm, se_mm) at r/R from each azimuth's mode fit.

    Azimuths whose mode fit fails are left out; FitError ``too_few_points`` if all are.
    """
    az, deg, val, se, _ = flap_at_radius_errors(
        table, r_over_R=r_over_R, hinge_offset_mm=hinge_offset_mm, order=order
    )
    return az, deg, val, se


def flap_at_radius_errors(
    table: FlapTable, *, r_over_R: float, hinge_offset_mm: float, order: int = 4
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], Errors]:
    """:func:`flap_at_radius` and the values' errors (the table's through each mode fit)."""
    x_h = hinge_offset_mm / table.tip_radius_mm
    az_out, deg, val, se = [], [], [], []
    errs: list[Errors] = []
    for az in np.unique(table.azimuth_index):
        t = table.at_azimuth(int(az))
        try:
            fit = fit_mode(t.r_over_R, t.flap_mm, hinge_r_over_R=x_h, order=order, errors=t.uncertainty())
        except ModeFitFailure:
            continue
        az_out.append(int(az))
        deg.append(float(t.azimuth_deg[0]))
        val.append(float(fit.evaluate(r_over_R)))
        se.append(float(fit.evaluate_se(r_over_R)[0]))
        station = fit.station_errors([r_over_R])
        assert station is not None
        errs.append(station)
    if not az_out:
        raise FitError("too_few_points", "no azimuth of the session has a mode fit")
    return np.array(az_out, dtype=np.int64), np.array(deg), np.array(val), np.array(se), Errors.stack(errs)


def cyclic_delta_at(
    cyclic: FlapTable,
    base: FlapTable,
    *,
    hinge_offset_mm: float,
    r_over_R: float = 0.7,
    order: int = 4,
    smooth_azimuths_per_rev: int | None = None,
) -> DeltaSeries:
    """The delta at r/R (default 0.7, as the paper) from each session's mode fit per azimuth.

    delta_se_mm from the mode fits' coefficient covariances. Smoothing as
    :func:`cyclic_delta_per_marker`.
    """
    ac, dc, vc, sc, ec = flap_at_radius_errors(
        cyclic, r_over_R=r_over_R, hinge_offset_mm=hinge_offset_mm, order=order
    )
    ab, _, vb, sb, eb = flap_at_radius_errors(
        base, r_over_R=r_over_R, hinge_offset_mm=hinge_offset_mm, order=order
    )
    common, ic, ib = np.intersect1d(ac, ab, return_indices=True)
    if common.size == 0:
        raise FitError("too_few_points", "the two sessions share no azimuth with a mode fit")
    return DeltaSeries(
        azimuth_index=common.astype(np.int64),
        azimuth_deg=dc[ic],
        delta_mm=_smooth(vc[ic], common, smooth_azimuths_per_rev)
        - _smooth(vb[ib], common, smooth_azimuths_per_rev),
        delta_se_mm=np.hypot(sc[ic], sb[ib]),
        r_over_R=float(r_over_R),
        errors=_difference(
            _smooth_errors(ec.select(ic), smooth_azimuths_per_rev),
            _smooth_errors(eb.select(ib), smooth_azimuths_per_rev),
        ),
    )


@dataclass(frozen=True)
class SineFit:
    """delta = amplitude sin(psi + phase) + offset, psi in degrees of rotor azimuth.

    amplitude_mm (d0 >= 0), phase_deg (d2, in (-180, 180]), offset_mm (d3), their standard
    errors (phase_se_deg 180 when the amplitude is 0), rms_mm, n_points, dof = n - 3.
    With the deltas' errors: each figure's expanded uncertainty at 95 % (``*_u95_*``, None
    when unknown), noise_floor_mm (the amplitude noise alone exceeds 5 % of the time) and
    significant (d0 above it), and errors (of alpha, beta, d3: delta = alpha sin psi +
    beta cos psi + d3).
    """

    amplitude_mm: float
    phase_deg: float
    offset_mm: float
    amplitude_se_mm: float
    phase_se_deg: float
    offset_se_mm: float
    rms_mm: float
    n_points: int
    dof: int
    weighted: bool
    amplitude_u95_mm: float | None = None
    phase_u95_deg: float | None = None
    offset_u95_mm: float | None = None
    noise_floor_mm: float | None = None
    significant: bool | None = None
    errors: Errors | None = None

    def evaluate(self, psi_deg: ArrayLike) -> NDArray[np.float64]:
        p = np.radians(np.asarray(psi_deg, dtype=np.float64))
        return np.asarray(self.amplitude_mm * np.sin(p + np.radians(self.phase_deg)) + self.offset_mm)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"model": "delta = d0 sin(psi + d2) + d3, d1 = 1/rev", **self.__dict__}
        out["errors"] = None if self.errors is None else self.errors.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SineFit:
        """The fit :meth:`to_dict` wrote (``model`` is a description, not read)."""
        return cls(
            amplitude_mm=float(data["amplitude_mm"]),
            phase_deg=float(data["phase_deg"]),
            offset_mm=float(data["offset_mm"]),
            amplitude_se_mm=float(data["amplitude_se_mm"]),
            phase_se_deg=float(data["phase_se_deg"]),
            offset_se_mm=float(data["offset_se_mm"]),
            rms_mm=float(data["rms_mm"]),
            n_points=int(data["n_points"]),
            dof=int(data["dof"]),
            weighted=bool(data["weighted"]),
            amplitude_u95_mm=_opt_float(data.get("amplitude_u95_mm")),
            phase_u95_deg=_opt_float(data.get("phase_u95_deg")),
            offset_u95_mm=_opt_float(data.get("offset_u95_mm")),
            noise_floor_mm=_opt_float(data.get("noise_floor_mm")),
            significant=None if data.get("significant") is None else bool(data["significant"]),
            errors=None if data.get("errors") is None else Errors.from_dict(data["errors"]),
        )


def _opt_float(v: Any) -> float | None:
    return None if v is None else float(v)


def _finite(v: float) -> float | None:
    f = float(v)
    return f if np.isfinite(f) else None


def fit_cyclic_sine(
    azimuth_deg: ArrayLike,
    delta_mm: ArrayLike,
    *,
    sigma_mm: ArrayLike | None = None,
    min_dof: int = 1,
    errors: Errors | None = None,
) -> SineFit:
    """The linear 1/rev sine fit of (n,) deltas (mm) at rotor azimuths (deg).

    sigma_mm: (n,) standard errors for weights (None: unweighted, errors scaled by the
    residual variance; weighted: absolute). Raises FitError ``too_few_points`` with fewer
    than 3 distinct azimuths or 3 + min_dof points, ``bad_weights`` for bad sigmas.
    ``errors``: the deltas' errors (n rows), carried through the fit to its U95s.
    """
    p = np.asarray(azimuth_deg, dtype=np.float64).ravel()
    d = np.asarray(delta_mm, dtype=np.float64).ravel()
    if p.shape != d.shape or not (np.all(np.isfinite(p)) and np.all(np.isfinite(d))):
        raise ValueError("fit_cyclic_sine: azimuth_deg and delta_mm must be finite and of one shape")
    distinct = np.unique(np.round(np.mod(p, 360.0), 9)).size
    if distinct < 3 or p.size < 3 + min_dof:
        raise FitError(
            "too_few_points",
            f"{p.size} deltas at {distinct} azimuths; a 1/rev sine needs 3 azimuths and {3 + min_dof}",
        )
    w = np.ones_like(p)
    if sigma_mm is not None:
        sig = np.asarray(sigma_mm, dtype=np.float64).ravel()
        if sig.shape != p.shape or not np.all(np.isfinite(sig)) or np.any(sig <= 0.0):
            raise FitError("bad_weights", "sigma_mm must be finite, positive and one per point")
        w = 1.0 / sig**2
    rad = np.radians(p)
    x = np.column_stack([np.sin(rad), np.cos(rad), np.ones_like(rad)])
    sw = np.sqrt(w)
    coef, _, rank, _ = np.linalg.lstsq(x * sw[:, None], d * sw, rcond=None)
    if rank < 3:
        raise FitError("ill_conditioned", "the azimuths do not determine a 1/rev sine")
    resid = d - x @ coef
    dof = int(p.size - 3)
    cov = np.linalg.inv((x * w[:, None]).T @ x)
    if sigma_mm is None:
        cov = cov * float(resid @ resid) / max(dof, 1)
    alpha, beta, off = (float(v) for v in coef)
    # alpha sin + beta cos = A sin(psi + d2): the harmonic form with (cos, sin) = (beta, alpha).
    amp, phase, amp_se, ph_se = amplitude_phase(beta, alpha, cov[np.ix_([1, 0], [1, 0])])
    budget: dict[str, Any] = {}
    if errors is not None:
        if errors.n != p.size:
            raise ValueError(f"fit_cyclic_sine: errors for {errors.n} deltas, {p.size} given")
        coef_err = errors.linear(np.linalg.solve((x * w[:, None]).T @ x, (x * w[:, None]).T))
        pair = coef_err.select(np.array([1, 0]))  # (cos, sin) = (beta, alpha)
        amp_err, ph_err = amplitude_phase_errors(beta, alpha, pair)
        cb, pb = coef_err.budget(), pair.budget()
        sigma = float(np.sqrt(0.5 * (pb.u[0] ** 2 + pb.u[1] ** 2)))
        floor = float(noise_floor(sigma, float(min(pb.dof))))
        ph95 = float(ph_err.budget().u95[0])
        budget = {
            "amplitude_u95_mm": _finite(amp_err.budget().u95[0]),
            "phase_u95_deg": _finite(min(ph95, 180.0)) if np.isfinite(ph95) else None,
            "offset_u95_mm": _finite(cb.u95[2]),
            "noise_floor_mm": _finite(floor),
            "significant": None if not np.isfinite(floor) else bool(amp > floor),
            "errors": coef_err,
        }
    return SineFit(
        amplitude_mm=amp,
        phase_deg=phase,
        offset_mm=off,
        amplitude_se_mm=amp_se,
        phase_se_deg=ph_se,
        offset_se_mm=float(np.sqrt(cov[2, 2])),
        rms_mm=float(np.sqrt(np.mean(resid**2))),
        n_points=int(p.size),
        dof=dof,
        weighted=sigma_mm is not None,
        **budget,
    )
