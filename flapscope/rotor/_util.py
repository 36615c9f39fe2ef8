"""Small helpers shared by the rotor and analysis results: JSON-safe conversion and angles."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def float_list(values: ArrayLike) -> list[Any]:
    """A nested list of Python floats (JSON-safe) from an array of any shape."""
    arr = np.asarray(values, dtype=np.float64)
    out: list[Any] = arr.tolist() if arr.ndim else [float(arr)]
    return out


def int_list(values: ArrayLike) -> list[int]:
    """A flat list of Python ints (JSON-safe) from a 1-D integer array."""
    return [int(v) for v in np.asarray(values).ravel()]


def wrap_deg(angle_deg: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped into [-180, 180) degrees."""
    a = np.asarray(angle_deg, dtype=np.float64)
    return np.asarray((a + 180.0) % 360.0 - 180.0, dtype=np.float64)


def unit(v: ArrayLike) -> NDArray[np.float64]:
    """A vector scaled to unit length; raises ValueError for a zero vector."""
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if not np.isfinite(n) or n == 0.0:
        raise ValueError("cannot normalise a zero or non-finite vector")
    return np.asarray(a / n, dtype=np.float64)


def sorted_unique(values: Iterable[int]) -> list[int]:
    """The distinct values, ascending, as Python ints."""
    return sorted({int(v) for v in values})
