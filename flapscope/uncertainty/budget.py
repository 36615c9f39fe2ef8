"""The uncertainty budget of every published number: type A, type B, combined and expanded.

Every estimate Flapscope publishes (a flap, a mode value at a station, a harmonic, a
cyclic delta, a lead-lag angle) is a function of the samples it came from. Its error is
written as a sum of *parts*, each a linear factor over some independent unit random
variables (GUM, JCGM 100:2008, and its supplement 2 for vector quantities):

    error = sum over parts p of F_p z_p,   z_p ~ N(0, I)   (F_p: (n, q_p), one row an estimate)

- type A parts come from the scatter of repeated observations: the columns of a flap's
  scatter factor are the revolutions (column r: revolution r's deviation from the mean,
  over sqrt(n (n - 1)), so F F' is the sample covariance of the mean), with the degrees
  of freedom n - 1; an estimate made of one revolution has an *unknown* type A part
  (never 0), and so has every estimate that depends on it;
- type B parts come from a model's covariance: the calibration's parameter covariance
  Sigma_p = L L' through the point Jacobians dX/dp (flapscope.vision.calibration_uncertainty),
  the hub frame and the flap definition (point minus the reference), column i the
  effect of a one-sigma move along L's column i; infinite degrees of freedom.

Two estimates whose parts have the same ``name`` share those random variables: the flaps
of one campaign's sessions share their reference's scatter and the calibration, so a
difference between them (a cyclic delta, a comparison) subtracts those factors before
squaring and what they share cancels. Parts of different names are independent.

Everything downstream of the flap table is linear in it or nearly so: mode
coefficients and station values (:meth:`Errors.linear` with the fit's operator), harmonic
cos/sin components, cyclic deltas and their sine fit; amplitudes and phases are first-order
(delta method) functions of a (cos, sin) pair (:func:`amplitude_phase_errors`).

:meth:`Errors.budget` gives, per estimate, the standard uncertainty u (the root sum of
squares of the parts), its type A and type B parts, the effective degrees of freedom
(Welch-Satterthwaite), the coverage factor k95 (Student's t at those degrees of freedom),
the expanded U95 = k95 u and which source dominates. The general functions
:func:`combine`, :func:`welch_satterthwaite`, :func:`coverage_factor` and :func:`expand`
take plain arrays of parts, for any result that keeps its own (see docs/uncertainty.md).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

F64 = NDArray[np.float64]
Kind = Literal["A", "B"]
LEVEL = 0.95

#: The sources a budget names, in the order a table lists them.
SCATTER = "scatter"  # type A: the session's own revolutions
REFERENCE = "reference"  # type A: the reference session's revolutions (the zero of flap)
CALIBRATION = "calibration"  # type B: the calibration's parameter covariance


def coverage_factor(dof: ArrayLike, level: float = LEVEL) -> F64:
    """Student's t quantile (1 + level) / 2 at ``dof`` degrees of freedom (inf: the normal's).

    NaN where dof is NaN or below 1 (too few observations to say).
    """
    d = np.asarray(dof, dtype=np.float64)
    out = np.full(d.shape, np.nan)
    ok = np.isfinite(d) & (d >= 1.0)
    q = 0.5 * (1.0 + level)
    out[ok] = stats.t.ppf(q, d[ok])
    out[np.isinf(d) & (d > 0)] = stats.norm.ppf(q)
    return out


def combine(u_parts: ArrayLike, axis: int = 0) -> F64:
    """The root sum of squares of independent standard uncertainties along ``axis``."""
    u = np.asarray(u_parts, dtype=np.float64)
    return np.asarray(np.sqrt(np.sum(u * u, axis=axis)), dtype=np.float64)


def welch_satterthwaite(u_parts: ArrayLike, dof_parts: ArrayLike, axis: int = 0) -> F64:
    """Effective degrees of freedom u^4 / sum(u_i^4 / nu_i) of independent parts along ``axis``.

    A part with infinite dof adds nothing to the denominator; all parts zero gives inf.
    """
    u = np.asarray(u_parts, dtype=np.float64)
    nu = np.asarray(dof_parts, dtype=np.float64)
    total = np.sum(u * u, axis=axis) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(u > 0.0, u**4 / nu, 0.0)
        den = np.sum(terms, axis=axis)
        out = np.where(den > 0.0, total / den, np.inf)
    return np.asarray(out, dtype=np.float64)


def expand(u: ArrayLike, dof: ArrayLike, level: float = LEVEL) -> F64:
    """The expanded uncertainty k u, k = :func:`coverage_factor` (NaN where either is unknown)."""
    return np.asarray(coverage_factor(dof, level) * np.asarray(u, dtype=np.float64), dtype=np.float64)


def digest(*arrays: ArrayLike | str) -> str:
    """A short hex digest of arrays (their float64 bytes) and texts: a part's identity."""
    h = hashlib.sha256()
    for a in arrays:
        if isinstance(a, str):
            h.update(a.encode())
        else:
            h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Part:
    """One source of a vector's error: error_part = factor @ z, z ~ N(0, I_q).

    name: identity of the random variables z (parts of one name in two vectors are the
    same z). kind: ``A`` or ``B``. source: what the budget calls it (:data:`SCATTER`,
    :data:`REFERENCE`, :data:`CALIBRATION`). factor (n, q) in the estimates' unit. dof (n,):
    degrees of freedom of each estimate's part (inf for type B). unknown (n,) bool: the part
    exists but its size is not known (one revolution): every estimate it touches is unknown.
    """

    name: str
    kind: Kind
    source: str
    factor: F64
    dof: F64
    unknown: NDArray[np.bool_]

    def __post_init__(self) -> None:
        f = np.asarray(self.factor, dtype=np.float64)
        if f.ndim != 2:
            raise ValueError(f"Part {self.name!r}: factor must be (n, q), got shape {f.shape}")
        n = f.shape[0]
        d = np.broadcast_to(np.asarray(self.dof, dtype=np.float64), (n,)).copy()
        u = np.broadcast_to(np.asarray(self.unknown, dtype=np.bool_), (n,)).copy()
        if self.kind not in ("A", "B"):
            raise ValueError(f"Part {self.name!r}: kind must be 'A' or 'B', not {self.kind!r}")
        if not np.all(np.isfinite(f)):
            raise ValueError(f"Part {self.name!r}: factor holds NaN or infinite values")
        object.__setattr__(self, "factor", f)
        object.__setattr__(self, "dof", d)
        object.__setattr__(self, "unknown", u)

    @property
    def n(self) -> int:
        return int(self.factor.shape[0])

    @classmethod
    def type_a(
        cls, name: str, factor: ArrayLike, dof: ArrayLike, unknown: ArrayLike = False, source: str = SCATTER
    ) -> Part:
        """A type A part: ``dof`` and ``unknown`` (scalars or (n,)) broadcast over the rows."""
        f = np.asarray(factor, dtype=np.float64)
        n = f.shape[0]
        d = np.broadcast_to(np.asarray(dof, dtype=np.float64), (n,)).copy()
        u = np.broadcast_to(np.asarray(unknown, dtype=np.bool_), (n,)).copy()
        return cls(name, "A", source, f, d, u)

    @classmethod
    def type_b(cls, name: str, factor: ArrayLike, source: str = CALIBRATION) -> Part:
        """A type B part: infinite degrees of freedom, known everywhere."""
        f = np.asarray(factor, dtype=np.float64)
        return cls(name, "B", source, f, np.full(f.shape[0], np.inf), np.zeros(f.shape[0], dtype=np.bool_))

    def u(self) -> F64:
        """(n,) each estimate's standard uncertainty from this part (NaN where unknown)."""
        out = np.sqrt(np.sum(self.factor**2, axis=1))
        return np.asarray(np.where(self.unknown, np.nan, out), dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "source": self.source,
            "factor": self.factor.tolist(),
            "dof": [None if not math.isfinite(v) else float(v) for v in self.dof],
            "unknown": [bool(v) for v in self.unknown],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], n: int) -> Part:
        q = len(data["factor"][0]) if data["factor"] else 0
        factor = np.array(data["factor"], dtype=np.float64).reshape(n, q)
        dof = np.array([math.inf if v is None else float(v) for v in data["dof"]], dtype=np.float64)
        kind: Kind = "A" if data["kind"] == "A" else "B"
        return cls(
            str(data["name"]),
            kind,
            str(data["source"]),
            factor,
            dof,
            np.array(data["unknown"], dtype=np.bool_),
        )


@dataclass(frozen=True)
class Budget:
    """Per estimate (n,): the standard uncertainty and its parts, dof, k95, U95, what dominates.

    u: combined standard uncertainty; u_a, u_b: its type A and type B parts; by_source:
    each source's part; dof: Welch-Satterthwaite effective degrees of freedom (inf when
    only type B); k95: the coverage factor; u95 = k95 u. NaN (and dominant None) where an
    unknown part touches the estimate. dominant: the source with the largest part.
    """

    u: F64
    u_a: F64
    u_b: F64
    dof: F64
    k95: F64
    u95: F64
    dominant: tuple[str | None, ...]
    by_source: Mapping[str, F64]

    def __len__(self) -> int:
        return int(self.u.size)

    def at(self, i: int) -> dict[str, Any]:
        """Estimate i's budget as JSON-safe scalars (None for unknown or infinite)."""

        def f(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "u": f(self.u[i]),
            "u_a": f(self.u_a[i]),
            "u_b": f(self.u_b[i]),
            "dof": f(self.dof[i]),
            "k95": f(self.k95[i]),
            "u95": f(self.u95[i]),
            "dominant": self.dominant[i],
            "by_source": {k: f(v[i]) for k, v in self.by_source.items()},
        }


def _mixed_dof(contrib: F64, dof: F64) -> F64:
    """(k,) the degrees of freedom of combinations of estimates of one part: the mean of their
    dofs weighted by each one's contribution to the variance (inf where nothing contributes).

    A part's columns are shared random variables (a session's revolutions), so a
    combination's variance is estimated from the same revolutions as each estimate's: a
    mode value over 17 markers or a sine fit over 18 azimuths of 4 revolutions has 3 dof,
    and one azimuth with a dropped frame (2 dof) lowers it by its share, not to 2.
    """
    c = np.asarray(contrib, dtype=np.float64)
    d = np.broadcast_to(np.asarray(dof, dtype=np.float64), c.shape)
    total = c.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        fin = np.isfinite(d)
        weighted = np.where(fin, c * np.where(fin, d, 0.0), 0.0).sum(axis=1)
        inf_share = np.where(fin, 0.0, c).sum(axis=1)
        out = np.where(
            inf_share >= total, np.inf, weighted / np.where(total > inf_share, total - inf_share, 1.0)
        )
        out = np.where(total > 0.0, out, np.inf)
    return np.asarray(out, dtype=np.float64)


def _empty_budget(n: int) -> Budget:
    z = np.zeros(n)
    return Budget(z, z.copy(), z.copy(), np.full(n, np.inf), coverage_factor(np.full(n, np.inf)), z.copy(),
                  (None,) * n, {})  # fmt: skip


@dataclass(frozen=True)
class Errors:
    """The error of an (n,) vector of estimates as named linear parts (module docstring)."""

    n: int
    parts: tuple[Part, ...] = ()

    def __post_init__(self) -> None:
        for p in self.parts:
            if p.n != self.n:
                raise ValueError(f"Errors: part {p.name!r} has {p.n} rows, the vector {self.n}")
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"Errors: a part name appears twice: {names}")

    def part(self, name: str) -> Part | None:
        for p in self.parts:
            if p.name == name:
                return p
        return None

    # -- algebra -------------------------------------------------------------------------
    def linear(self, w: ArrayLike) -> Errors:
        """The error of W x for a (k, n) matrix W: each factor W F; unknown where W draws on an
        unknown estimate without a pooled scatter (:func:`scatter_factor`); each part's dof the
        mean of the dofs of the estimates W draws on, weighted by what each contributes
        (|W_kj F_j|^2; see :func:`_mixed_dof`)."""
        mat = np.atleast_2d(np.asarray(w, dtype=np.float64))
        if mat.shape[1] != self.n:
            raise ValueError(f"Errors.linear: W has {mat.shape[1]} columns, the vector {self.n} rows")
        uses = mat != 0.0
        parts = []
        for p in self.parts:
            norms = np.sum(p.factor**2, axis=1)
            contrib = mat**2 * norms[None, :]
            dof = _mixed_dof(contrib, p.dof[None, :])
            # An unknown estimate with no pooled scatter (scatter_factor) makes what uses it unknown.
            bare = p.unknown & (norms == 0.0)
            unknown = np.any(uses & bare[None, :], axis=1)
            parts.append(Part(p.name, p.kind, p.source, mat @ p.factor, dof, unknown))
        return Errors(mat.shape[0], tuple(parts))

    def select(self, index: ArrayLike) -> Errors:
        """The rows at ``index`` (an int array or a bool mask)."""
        idx = np.asarray(index)
        if idx.dtype == np.bool_:
            idx = np.flatnonzero(idx)
        parts = tuple(
            Part(p.name, p.kind, p.source, p.factor[idx], p.dof[idx], p.unknown[idx]) for p in self.parts
        )
        return Errors(int(idx.size), parts)

    def add(self, other: Errors, *, sign: float = 1.0) -> Errors:
        """The error of x + sign y for two vectors of one length (shared parts add before squaring)."""
        if other.n != self.n:
            raise ValueError(f"Errors.add: lengths {self.n} and {other.n} differ")
        out: list[Part] = []
        seen = set()
        for p in self.parts:
            q = other.part(p.name)
            if q is None:
                out.append(p)
                continue
            seen.add(p.name)
            if q.factor.shape[1] != p.factor.shape[1]:
                raise ValueError(
                    f"Errors.add: part {p.name!r} has {p.factor.shape[1]} and {q.factor.shape[1]} columns"
                )
            contrib = np.stack([np.sum(p.factor**2, axis=1), np.sum(q.factor**2, axis=1)], axis=1)
            dof = _mixed_dof(contrib, np.stack([p.dof, q.dof], axis=1))
            merged = p.factor + sign * q.factor
            # One shared estimate on both sides cancels exactly: what is unknown about it goes too.
            cancelled = np.all(merged == 0.0, axis=1) & (contrib[:, 0] > 0.0)
            out.append(Part(p.name, p.kind, p.source, merged, dof, (p.unknown | q.unknown) & ~cancelled))
        for q in other.parts:
            if q.name not in seen:
                out.append(Part(q.name, q.kind, q.source, sign * q.factor, q.dof, q.unknown))
        return Errors(self.n, tuple(out))

    def scaled(self, s: ArrayLike) -> Errors:
        """The error of s * x, elementwise by (n,) s (or a scalar)."""
        sc = np.broadcast_to(np.asarray(s, dtype=np.float64), (self.n,))
        return Errors(
            self.n,
            tuple(
                Part(p.name, p.kind, p.source, p.factor * sc[:, None], p.dof, p.unknown) for p in self.parts
            ),
        )

    @staticmethod
    def stack(vectors: Sequence[Errors]) -> Errors:
        """The vectors one after the other: parts of one name share their columns (zero rows
        where a vector lacks the part)."""
        n = sum(v.n for v in vectors)
        names: dict[str, Part] = {}
        for v in vectors:
            for p in v.parts:
                if p.name in names and names[p.name].factor.shape[1] != p.factor.shape[1]:
                    raise ValueError(f"Errors.stack: part {p.name!r} has different column counts")
                names.setdefault(p.name, p)
        parts = []
        for name, proto in names.items():
            q = proto.factor.shape[1]
            factor = np.zeros((n, q))
            dof = np.full(n, np.inf)
            unknown = np.zeros(n, dtype=np.bool_)
            start = 0
            for v in vectors:
                got = v.part(name)
                if got is not None:
                    factor[start : start + v.n] = got.factor
                    dof[start : start + v.n] = got.dof
                    unknown[start : start + v.n] = got.unknown
                start += v.n
            parts.append(Part(name, proto.kind, proto.source, factor, dof, unknown))
        return Errors(n, tuple(parts))

    # -- figures -------------------------------------------------------------------------
    def covariance(self, *, kind: Kind | None = None) -> F64:
        """(n, n) the covariance of the parts (of one kind, or all)."""
        cov = np.zeros((self.n, self.n))
        for p in self.parts:
            if kind is None or p.kind == kind:
                cov += p.factor @ p.factor.T
        return cov

    def unknown(self) -> NDArray[np.bool_]:
        out = np.zeros(self.n, dtype=np.bool_)
        for p in self.parts:
            out |= p.unknown
        return out

    def dof(self) -> F64:
        """(n,) effective degrees of freedom of each estimate (Welch-Satterthwaite over the parts)."""
        if not self.parts:
            return np.full(self.n, np.inf)
        u = np.array([np.sqrt(np.sum(p.factor**2, axis=1)) for p in self.parts])
        nu = np.array([p.dof for p in self.parts])
        return welch_satterthwaite(u, nu)

    def budget(self, level: float = LEVEL) -> Budget:
        """Each estimate's budget (see :class:`Budget`)."""
        if not self.parts:
            return _empty_budget(self.n)
        u_p = np.array([np.sqrt(np.sum(p.factor**2, axis=1)) for p in self.parts])
        nu = np.array([p.dof for p in self.parts])
        kinds = np.array([p.kind for p in self.parts])
        unknown = self.unknown()
        u = combine(u_p)
        u_a = combine(u_p[kinds == "A"]) if np.any(kinds == "A") else np.zeros(self.n)
        u_b = combine(u_p[kinds == "B"]) if np.any(kinds == "B") else np.zeros(self.n)
        dof = welch_satterthwaite(u_p, nu)
        by_source: dict[str, F64] = {}
        for p, up in zip(self.parts, u_p, strict=True):
            prev = by_source.get(p.source)
            by_source[p.source] = up if prev is None else np.hypot(prev, up)
        sources = list(by_source)
        stack = np.array([by_source[s] for s in sources])
        dominant: list[str | None] = []
        for i in range(self.n):
            if unknown[i]:
                dominant.append(None)
            elif u[i] > 0.0:
                dominant.append(sources[int(np.argmax(stack[:, i]))])
            else:
                dominant.append(None)
        nan = np.where(unknown, np.nan, 1.0)
        k95 = coverage_factor(dof, level) * nan
        return Budget(
            u=u * nan,
            u_a=u_a * nan,
            u_b=u_b,
            dof=dof * nan,
            k95=k95,
            u95=k95 * u,
            dominant=tuple(dominant),
            by_source={s: v * np.where(unknown, np.nan, 1.0) for s, v in by_source.items()},
        )

    # -- JSON ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n, "parts": [p.to_dict() for p in self.parts]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Errors:
        n = int(data["n"])
        return cls(n, tuple(Part.from_dict(p, n) for p in data["parts"]))


__all__ = [
    "CALIBRATION",
    "LEVEL",
    "REFERENCE",
    "SCATTER",
    "Budget",
    "Errors",
    "Part",
    "combine",
    "coverage_factor",
    "digest",
    "expand",
    "welch_satterthwaite",
]
