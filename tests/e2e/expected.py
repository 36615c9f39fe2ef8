"""What the dashboard should plot, computed here from the API's JSON the way the results define
it (not the way the page's JavaScript does): fitted curves from their coefficients, tip flap
for the collective sweep, the per-revolution series of a time law."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

# Values the page copies from the API (flap, std, spectrum, points) must be equal exactly: JSON
# numbers survive the round trip through JavaScript doubles unchanged. Curves the page
# evaluates from coefficients (polynomials in r/R, sums of sines) differ from these
# evaluations only by rounding order: terms of up to a few hundred mm summed in doubles,
# about 1e-13 mm; 1e-9 mm leaves room and is still a millionth of a pixel's worth of flap.
CURVE_ABS_MM = 1e-9


def polyval(coefficients: Sequence[float], x: float) -> float:
    """h(x) = sum_k c_k x^k (mode fits: mm, x = r/R)."""
    return sum(c * x**k for k, c in enumerate(coefficients))


def harmonic_law(fit: dict[str, Any], psi_deg: float, order: int | None = None) -> float:
    """A harmonic time law at rotor azimuth psi: a0 + sum_k a_k cos k psi + b_k sin k psi (mm),
    over k up to ``order`` (None: every harmonic)."""
    p = math.radians(psi_deg)
    return float(fit["offset_mm"]) + sum(
        h["a_cos_mm"] * math.cos(h["k"] * p) + h["b_sin_mm"] * math.sin(h["k"] * p)
        for h in fit["harmonics"]
        if order is None or h["k"] <= order
    )


def mode_u95(mode: dict[str, Any], x: float) -> float | None:
    """A mode fit's U95 at r/R = x from its budget: u_k95 sqrt(v' u_cov v), v = (1, x, .., x^P)."""
    if mode.get("u_cov") is None or mode.get("u_k95") is None:
        return None
    v = [x**k for k in range(len(mode["u_cov"]))]
    s = sum(v[i] * mode["u_cov"][i][j] * v[j] for i in range(len(v)) for j in range(len(v)))
    return float(mode["u_k95"]) * math.sqrt(max(s, 0.0))


def paper_law(fit: dict[str, Any], n: float, azimuths_per_rev: int) -> float:
    """The paper's free-frequency fit at sample number n of its series: mean + sum b sin(w n + phi)."""
    return float(fit["mean_mm"]) + sum(
        t["amplitude_mm"]
        * math.sin(2.0 * math.pi * t["per_rev"] * n / azimuths_per_rev + math.radians(t["phase_deg"]))
        for t in fit["terms"]
    )


def cyclic_sine(fit: dict[str, Any], psi_deg: float) -> float:
    """A cyclic delta's sine fit d0 sin(psi + d2) + d3 (mm)."""
    return float(fit["amplitude_mm"] * math.sin(math.radians(psi_deg + fit["phase_deg"])) + fit["offset_mm"])


def tip_flap(flap: Sequence[dict[str, Any]]) -> float:
    """The outermost marker's flap averaged over the azimuths (mm): the sweep's tip flap."""
    radius: dict[int, list[float]] = {}
    for r in flap:
        radius.setdefault(r["marker_id"], []).append(r["r_over_R"])
    tip = max(radius, key=lambda m: sum(radius[m]) / len(radius[m]))
    values = [r["flap_mm"] for r in flap if r["marker_id"] == tip]
    return sum(values) / len(values)


def rows_at(flap: Sequence[dict[str, Any]], **match: Any) -> list[dict[str, Any]]:
    """The flap rows matching every key=value given."""
    return [r for r in flap if all(r[k] == v for k, v in match.items())]


def split_none(values: Sequence[float | None]) -> list[list[float]]:
    """Runs of values between the None gaps of a plotly line."""
    runs: list[list[float]] = [[]]
    for v in values:
        if v is None:
            runs.append([])
        else:
            runs[-1].append(v)
    return [r for r in runs if r]
