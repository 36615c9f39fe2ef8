"""Two sessions' results, A - B, each difference with its combined U95 and whether it is beyond the noise.

For flap (per azimuth and marker), the time laws' harmonics (cos, sin, amplitude, phase per
marker and k) and the cyclic deltas (per azimuth at r/R, and the sine fit's d0, d2, d3), the
difference of A's and B's estimates carries the error A's parts minus B's
(:meth:`flapscope.uncertainty.Errors.add`): two sessions of one campaign share their
reference and their calibration, so what those move alike cancels before the parts are
squared; sessions of different campaigns share nothing and their uncertainties add. A
difference is marked beyond the noise when its 95 % interval, diff +- U95, leaves out 0
(None when U95 is unknown).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.analysis.cyclic import SineFit
from flapscope.analysis.cyclic_results import CyclicResult
from flapscope.analysis.harmonics import HarmonicFit
from flapscope.analysis.laws import TimeLaws
from flapscope.rotor.flap import FlapTable
from flapscope.uncertainty import Errors, amplitude_phase_errors

F64 = NDArray[np.float64]


def _f(v: float) -> float | None:
    x = float(v)
    return x if math.isfinite(x) else None


def _rows(
    keys: Sequence[Mapping[str, Any]], a: F64, b: F64, errors: Errors, *, angle: Sequence[bool] | None = None
) -> list[dict[str, Any]]:
    """One dict a difference: its keys, a, b, diff (angles wrapped to (-180, 180]), u, U95, dof, beyond."""
    bud = errors.budget()
    out = []
    for i, key in enumerate(keys):
        d = float(a[i] - b[i])
        if angle is not None and angle[i]:
            d = (d + 180.0) % 360.0 - 180.0
            d = 180.0 if d == -180.0 else d
        u95 = _f(bud.u95[i])
        out.append(
            {
                **key,
                "a": float(a[i]),
                "b": float(b[i]),
                "diff": d,
                "u": _f(bud.u[i]),
                "u95": u95,
                "dof": _f(bud.dof[i]),
                "beyond_noise": None if u95 is None else bool(abs(d) > u95),
            }
        )
    return out


def flap_difference(a: FlapTable, b: FlapTable) -> list[dict[str, Any]]:
    """A's flap minus B's at every (azimuth_index, marker_id) both have."""
    ib = {(int(x), int(m)): i for i, (x, m) in enumerate(zip(b.azimuth_index, b.marker_id, strict=True))}
    pairs = [
        (i, ib[(int(x), int(m))])
        for i, (x, m) in enumerate(zip(a.azimuth_index, a.marker_id, strict=True))
        if (int(x), int(m)) in ib
    ]
    if not pairs:
        return []
    ia = np.array([p[0] for p in pairs], dtype=np.int64)
    jb = np.array([p[1] for p in pairs], dtype=np.int64)
    errors = a.uncertainty().select(ia).add(b.uncertainty().select(jb), sign=-1.0)
    keys = [
        {
            "azimuth_index": int(a.azimuth_index[i]),
            "azimuth_deg": float(a.azimuth_deg[i]),
            "marker_id": int(a.marker_id[i]),
        }
        for i in ia
    ]
    return _rows(keys, a.flap_mm[ia], b.flap_mm[jb], errors)


def _law_pieces(fit: HarmonicFit, ks: Sequence[int]) -> tuple[F64, Errors]:
    """(values, errors) of (a_k, b_k, A_k, phi_k) for each k, in that order per k."""
    assert fit.errors is not None
    index = {h.k: i for i, h in enumerate(fit.harmonics)}
    pick = [index[k] for k in ks]
    rows = np.array([[1 + 2 * i, 2 + 2 * i] for i in pick], dtype=np.int64).ravel()
    pairs = fit.errors.select(rows)
    hs = [fit.harmonics[i] for i in pick]
    amp, ph = amplitude_phase_errors([h.a_cos_mm for h in hs], [h.b_sin_mm for h in hs], pairs)
    order = []
    for j in range(len(ks)):
        order += [2 * j, 2 * j + 1, 2 * len(ks) + j, 3 * len(ks) + j]
    stacked = Errors.stack([pairs, amp, ph]).select(np.array(order, dtype=np.int64))
    values = np.array([v for h in hs for v in (h.a_cos_mm, h.b_sin_mm, h.amplitude_mm, h.phase_deg)])
    return values, stacked


QUANTITIES = ("a_cos_mm", "b_sin_mm", "amplitude_mm", "phase_deg")


def harmonic_difference(a: TimeLaws, b: TimeLaws) -> list[dict[str, Any]]:
    """A's harmonics minus B's, per marker both have a law with a budget and k both fitted."""
    laws_b = {law.marker_id: law for law in b.laws}
    out: list[dict[str, Any]] = []
    for law in a.laws:
        other = laws_b.get(law.marker_id)
        fa = law.harmonic_fit
        fb = None if other is None else other.harmonic_fit
        if fa is None or fb is None or fa.errors is None or fb.errors is None:
            continue
        ks = sorted({h.k for h in fa.harmonics} & {h.k for h in fb.harmonics})
        if not ks:
            continue
        va, ea = _law_pieces(fa, ks)
        vb, eb = _law_pieces(fb, ks)
        keys = [{"marker_id": law.marker_id, "k": k, "quantity": q} for k in ks for q in QUANTITIES]
        angle = [q == "phase_deg" for _ in ks for q in QUANTITIES]
        out += _rows(keys, va, vb, ea.add(eb, sign=-1.0), angle=angle)
    return out


def _fit_pieces(fit: SineFit) -> tuple[F64, Errors]:
    """(values, errors) of (d0, d2, d3) of a cyclic sine fit."""
    assert fit.errors is not None
    # errors over (alpha, beta, d3); d0 sin(psi + d2) = alpha sin + beta cos: (cos, sin) = (beta, alpha).
    pair = fit.errors.select(np.array([1, 0]))
    cos_sin = (
        fit.amplitude_mm * math.sin(math.radians(fit.phase_deg)),
        fit.amplitude_mm * math.cos(math.radians(fit.phase_deg)),
    )
    amp, ph = amplitude_phase_errors(cos_sin[0], cos_sin[1], pair)
    errors = Errors.stack([amp, ph, fit.errors.select(np.array([2]))])
    return np.array([fit.amplitude_mm, fit.phase_deg, fit.offset_mm]), errors


def cyclic_difference(a: CyclicResult, b: CyclicResult) -> list[dict[str, Any]]:
    """A's cyclic deltas at r/R minus B's per azimuth both have, and their sine fits' d0, d2, d3."""
    da, db = a.deltas, b.deltas
    out: list[dict[str, Any]] = []
    if da is not None and db is not None and da.errors is not None and db.errors is not None:
        common, ia, ib = np.intersect1d(da.azimuth_index, db.azimuth_index, return_indices=True)
        if common.size:
            errors = da.errors.select(ia).add(db.errors.select(ib), sign=-1.0)
            keys = [
                {"quantity": "delta_mm", "azimuth_index": int(x), "azimuth_deg": float(da.azimuth_deg[i])}
                for x, i in zip(common, ia, strict=True)
            ]
            out += _rows(keys, da.delta_mm[ia], db.delta_mm[ib], errors)
    if a.fit is not None and b.fit is not None and a.fit.errors is not None and b.fit.errors is not None:
        va, ea = _fit_pieces(a.fit)
        vb, eb = _fit_pieces(b.fit)
        keys = [
            {"quantity": q, "azimuth_index": None, "azimuth_deg": None}
            for q in ("amplitude_mm", "phase_deg", "offset_mm")
        ]
        out += _rows(keys, va, vb, ea.add(eb, sign=-1.0), angle=[False, True, False])
    return out


@dataclass(frozen=True)
class Comparison:
    """A - B for two sessions: flap, harmonics and cyclic deltas, each difference with its U95.

    shared: the sources of uncertainty the two have in common (their parts' names agree),
    which cancel in the differences: ``reference``, ``calibration``.
    """

    a: str
    b: str
    flap: tuple[dict[str, Any], ...]
    harmonics: tuple[dict[str, Any], ...]
    cyclic: tuple[dict[str, Any], ...]
    shared: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        def count(rows: Sequence[Mapping[str, Any]]) -> dict[str, int]:
            return {
                "compared": len(rows),
                "beyond_noise": sum(1 for r in rows if r["beyond_noise"]),
                "unknown": sum(1 for r in rows if r["beyond_noise"] is None),
            }

        return {
            "a": self.a,
            "b": self.b,
            "shared": list(self.shared),
            "counts": {
                "flap": count(self.flap),
                "harmonics": count(self.harmonics),
                "cyclic": count(self.cyclic),
            },
            "flap": list(self.flap),
            "harmonics": list(self.harmonics),
            "cyclic": list(self.cyclic),
        }


def compare_results(
    a: str,
    b: str,
    *,
    flap: tuple[FlapTable, FlapTable] | None,
    laws: tuple[TimeLaws, TimeLaws] | None = None,
    cyclic: tuple[CyclicResult, CyclicResult] | None = None,
) -> Comparison:
    """A - B of what both sessions have (``a``, ``b``: what to call them)."""
    shared: set[str] = set()
    if flap is not None:
        names_b = {p.name for p in flap[1].uncertainty().parts}
        shared = {p.source for p in flap[0].uncertainty().parts if p.name in names_b}
    return Comparison(
        a=a,
        b=b,
        flap=tuple(flap_difference(*flap)) if flap is not None else (),
        harmonics=tuple(harmonic_difference(*laws)) if laws is not None else (),
        cyclic=tuple(cyclic_difference(*cyclic)) if cyclic is not None else (),
        shared=tuple(sorted(shared)),
    )


__all__ = [
    "Comparison",
    "compare_results",
    "cyclic_difference",
    "flap_difference",
    "harmonic_difference",
]
