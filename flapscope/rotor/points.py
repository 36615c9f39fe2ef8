"""The long table of labelled 3D marker points that the rotor analysis starts from.

One row per observation of one marker in one frame: which revolution, which azimuth
index, which marker id, where (mm) and, optionally, how uncertain (mm^2). The table does
not say its frame: each function that takes one says whether it expects rig-frame (the
left camera's frame) or hub-frame points.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The keys of a row of :meth:`PointTable.to_rows` (covariance keys only with a covariance).
ROW_KEYS: tuple[str, ...] = ("revolution", "azimuth_index", "marker_id", "x_mm", "y_mm", "z_mm")
#: Upper-triangle covariance keys of a row, in this order.
COV_KEYS: tuple[str, ...] = (
    "cov_xx_mm2",
    "cov_xy_mm2",
    "cov_xz_mm2",
    "cov_yy_mm2",
    "cov_yz_mm2",
    "cov_zz_mm2",
)
_TRIU = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _as_index(name: str, values: ArrayLike) -> NDArray[np.int64]:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f"PointTable.{name}: expected shape (K,), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating) or not np.all(np.isfinite(arr)):
            raise ValueError(f"PointTable.{name}: expected integers, got dtype {arr.dtype}")
        if not np.all(arr == np.round(arr)):
            raise ValueError(f"PointTable.{name}: expected whole numbers, got fractional values")
    return np.ascontiguousarray(arr, dtype=np.int64)


@dataclass(frozen=True)
class PointTable:
    """Labelled 3D marker points.

    revolution, azimuth_index, marker_id: (K,) int64.
    xyz_mm: (K, 3) float64, mm, (x, y, z) in the rig frame or the hub frame.
    cov_mm2: (K, 3, 3) float64, mm^2, each point's covariance in the same frame, or None.

    Arrays are converted to these dtypes on construction; shapes, finiteness and
    covariance symmetry are checked, raising ValueError that names the field.
    """

    revolution: NDArray[np.int64]
    azimuth_index: NDArray[np.int64]
    marker_id: NDArray[np.int64]
    xyz_mm: NDArray[np.float64]
    cov_mm2: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        rev = _as_index("revolution", self.revolution)
        az = _as_index("azimuth_index", self.azimuth_index)
        mid = _as_index("marker_id", self.marker_id)
        k = rev.shape[0]
        if az.shape[0] != k or mid.shape[0] != k:
            raise ValueError(
                "PointTable: revolution, azimuth_index and marker_id must have the same length, "
                f"got {rev.shape[0]}, {az.shape[0]}, {mid.shape[0]}"
            )
        xyz = np.ascontiguousarray(np.asarray(self.xyz_mm, dtype=np.float64))
        if xyz.ndim != 2 or xyz.shape != (k, 3):
            raise ValueError(f"PointTable.xyz_mm: expected shape ({k}, 3), got {xyz.shape}")
        if not np.all(np.isfinite(xyz)):
            raise ValueError("PointTable.xyz_mm: contains NaN or infinite values")
        if np.any(az < 0):
            raise ValueError("PointTable.azimuth_index: negative azimuth index")
        cov = None
        if self.cov_mm2 is not None:
            cov = np.ascontiguousarray(np.asarray(self.cov_mm2, dtype=np.float64))
            if cov.shape != (k, 3, 3):
                raise ValueError(f"PointTable.cov_mm2: expected shape ({k}, 3, 3), got {cov.shape}")
            if not np.all(np.isfinite(cov)):
                raise ValueError("PointTable.cov_mm2: contains NaN or infinite values")
            scale = max(float(np.max(np.abs(cov))) if cov.size else 0.0, 1e-300)
            if not np.allclose(cov, np.swapaxes(cov, 1, 2), rtol=0.0, atol=1e-9 * scale):
                raise ValueError("PointTable.cov_mm2: covariances must be symmetric")
            if cov.size and np.any(np.diagonal(cov, axis1=1, axis2=2) < 0.0):
                raise ValueError("PointTable.cov_mm2: negative variance on a diagonal")
        object.__setattr__(self, "revolution", rev)
        object.__setattr__(self, "azimuth_index", az)
        object.__setattr__(self, "marker_id", mid)
        object.__setattr__(self, "xyz_mm", xyz)
        object.__setattr__(self, "cov_mm2", cov)

    def __len__(self) -> int:
        return int(self.revolution.shape[0])

    @classmethod
    def empty(cls, *, with_cov: bool = False) -> PointTable:
        """A table with no rows."""
        z = np.zeros(0, dtype=np.int64)
        cov = np.zeros((0, 3, 3)) if with_cov else None
        return cls(z, z.copy(), z.copy(), np.zeros((0, 3)), cov)

    def select(self, mask: ArrayLike) -> PointTable:
        """The rows where ``mask`` (a (K,) bool array, or an integer index array) selects."""
        m = np.asarray(mask)
        if m.dtype == np.bool_ and m.shape != (len(self),):
            raise ValueError(f"PointTable.select: boolean mask of shape {m.shape}, expected ({len(self)},)")
        return PointTable(
            self.revolution[m],
            self.azimuth_index[m],
            self.marker_id[m],
            self.xyz_mm[m],
            None if self.cov_mm2 is None else self.cov_mm2[m],
        )

    def with_xyz(self, xyz_mm: ArrayLike, cov_mm2: ArrayLike | None = None) -> PointTable:
        """The same labels with new coordinates (and covariances), e.g. in another frame."""
        return PointTable(
            self.revolution,
            self.azimuth_index,
            self.marker_id,
            np.asarray(xyz_mm, dtype=np.float64),
            None if cov_mm2 is None else np.asarray(cov_mm2, dtype=np.float64),
        )

    @staticmethod
    def concat(tables: Sequence[PointTable]) -> PointTable:
        """All rows of ``tables`` in order; covariances kept only if every table has them."""
        if not tables:
            return PointTable.empty()
        covs = [t.cov_mm2 for t in tables]
        cov = None if any(c is None for c in covs) else np.concatenate([c for c in covs if c is not None])
        return PointTable(
            np.concatenate([t.revolution for t in tables]),
            np.concatenate([t.azimuth_index for t in tables]),
            np.concatenate([t.marker_id for t in tables]),
            np.concatenate([t.xyz_mm for t in tables]),
            cov,
        )

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, Any]]) -> PointTable:
        """A table from rows with the keys of :data:`ROW_KEYS` (and all of :data:`COV_KEYS`, or none)."""
        rows = list(rows)
        if not rows:
            return cls.empty()
        missing = [k for k in ROW_KEYS if k not in rows[0]]
        if missing:
            raise ValueError(f"PointTable.from_rows: row 0 lacks {', '.join(missing)}")
        with_cov = all(k in rows[0] for k in COV_KEYS)
        try:
            rev = np.array([int(r["revolution"]) for r in rows], dtype=np.int64)
            az = np.array([int(r["azimuth_index"]) for r in rows], dtype=np.int64)
            mid = np.array([int(r["marker_id"]) for r in rows], dtype=np.int64)
            xyz = np.array([[float(r["x_mm"]), float(r["y_mm"]), float(r["z_mm"])] for r in rows])
            cov = None
            if with_cov:
                cov = np.zeros((len(rows), 3, 3))
                for n, (i, j) in enumerate(_TRIU):
                    vals = np.array([float(r[COV_KEYS[n]]) for r in rows])
                    cov[:, i, j] = vals
                    cov[:, j, i] = vals
        except KeyError as exc:
            raise ValueError(f"PointTable.from_rows: a row lacks {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            raise ValueError(f"PointTable.from_rows: a value is not a number: {exc}") from exc
        return cls(rev, az, mid, xyz, cov)

    def to_rows(self) -> list[dict[str, Any]]:
        """One JSON-safe dict a row: :data:`ROW_KEYS`, then :data:`COV_KEYS` if there are covariances."""
        out: list[dict[str, Any]] = []
        for n in range(len(self)):
            row: dict[str, Any] = {
                "revolution": int(self.revolution[n]),
                "azimuth_index": int(self.azimuth_index[n]),
                "marker_id": int(self.marker_id[n]),
                "x_mm": float(self.xyz_mm[n, 0]),
                "y_mm": float(self.xyz_mm[n, 1]),
                "z_mm": float(self.xyz_mm[n, 2]),
            }
            if self.cov_mm2 is not None:
                for key, (i, j) in zip(COV_KEYS, _TRIU, strict=True):
                    row[key] = float(self.cov_mm2[n, i, j])
            out.append(row)
        return out

    def to_dict(self) -> dict[str, Any]:
        """Columns as JSON-safe lists: the row keys' columns, and ``cov_mm2`` (K, 3, 3) or None."""
        return {
            "revolution": [int(v) for v in self.revolution],
            "azimuth_index": [int(v) for v in self.azimuth_index],
            "marker_id": [int(v) for v in self.marker_id],
            "xyz_mm": self.xyz_mm.tolist(),
            "cov_mm2": None if self.cov_mm2 is None else self.cov_mm2.tolist(),
        }

    def marker_ids(self) -> list[int]:
        """The distinct marker ids, ascending."""
        return [int(v) for v in np.unique(self.marker_id)]

    def azimuth_indices(self) -> list[int]:
        """The distinct azimuth indices, ascending."""
        return [int(v) for v in np.unique(self.azimuth_index)]

    def revolutions(self) -> list[int]:
        """The distinct revolutions, ascending."""
        return [int(v) for v in np.unique(self.revolution)]
