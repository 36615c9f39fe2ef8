"""PointTable: validation with clear messages, selection, concatenation and row round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flapscope.rotor.points import COV_KEYS, ROW_KEYS, PointTable


def _table(k: int = 4, *, cov: bool = True) -> PointTable:
    rng = np.random.default_rng(0)
    a = rng.standard_normal((k, 3, 3))
    return PointTable(
        revolution=np.arange(k) // 2,
        azimuth_index=np.arange(k) % 2,
        marker_id=np.arange(k) + 1,
        xyz_mm=rng.standard_normal((k, 3)) * 100.0,
        cov_mm2=np.einsum("kij,klj->kil", a, a) if cov else None,
    )


def test_dtypes_are_normalised() -> None:
    t = PointTable([0, 1], [0, 0], [1.0, 2.0], [[0, 0, 0], [1, 2, 3]])
    assert t.revolution.dtype == np.int64 and t.marker_id.dtype == np.int64
    assert t.xyz_mm.dtype == np.float64 and t.cov_mm2 is None
    assert len(t) == 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"xyz_mm": np.zeros((3, 2))}, r"xyz_mm: expected shape \(3, 3\), got \(3, 2\)"),
        ({"marker_id": [1, 2]}, "must have the same length, got 3, 3, 2"),
        ({"marker_id": [1.5, 2, 3]}, "marker_id: expected whole numbers"),
        ({"revolution": np.zeros((3, 1))}, r"revolution: expected shape \(K,\)"),
        ({"xyz_mm": [[0, 0, np.nan]] * 3}, "xyz_mm: contains NaN"),
        ({"cov_mm2": np.zeros((3, 3))}, r"cov_mm2: expected shape \(3, 3, 3\)"),
        ({"cov_mm2": np.tile([[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]], (3, 1, 1))}, "must be symmetric"),
        ({"cov_mm2": np.tile(-np.eye(3), (3, 1, 1))}, "negative variance"),
        ({"azimuth_index": [0, -1, 2]}, "negative azimuth index"),
    ],
)
def test_validation_messages(kwargs: dict[str, object], message: str) -> None:
    base: dict[str, object] = {
        "revolution": [0, 0, 0],
        "azimuth_index": [0, 1, 2],
        "marker_id": [1, 2, 3],
        "xyz_mm": np.zeros((3, 3)),
    }
    base.update(kwargs)
    with pytest.raises(ValueError, match=message):
        PointTable(**base)  # type: ignore[arg-type]


def test_select_and_concat() -> None:
    t = _table(6)
    sel = t.select(t.marker_id % 2 == 0)
    assert sel.marker_id.tolist() == [2, 4, 6]
    assert sel.cov_mm2 is not None and np.array_equal(sel.cov_mm2, t.cov_mm2[1::2])  # type: ignore[index]
    both = PointTable.concat([sel, t.select(t.marker_id % 2 == 1)])
    assert sorted(both.marker_id.tolist()) == [1, 2, 3, 4, 5, 6]
    # A table without covariances drops them from the concatenation rather than inventing any.
    mixed = PointTable.concat([t, _table(2, cov=False)])
    assert len(mixed) == 8 and mixed.cov_mm2 is None
    with pytest.raises(ValueError, match="boolean mask of shape"):
        t.select(np.ones(3, dtype=bool))


@pytest.mark.parametrize("cov", [True, False])
def test_rows_round_trip_exactly(cov: bool) -> None:
    t = _table(5, cov=cov)
    rows = json.loads(json.dumps(t.to_rows(), allow_nan=False))
    assert list(rows[0]) == list(ROW_KEYS) + (list(COV_KEYS) if cov else [])
    back = PointTable.from_rows(rows)
    assert np.array_equal(back.xyz_mm, t.xyz_mm)  # JSON keeps float64 exactly (repr round trip)
    assert np.array_equal(back.marker_id, t.marker_id)
    if cov:
        assert back.cov_mm2 is not None and t.cov_mm2 is not None
        assert np.allclose(back.cov_mm2, t.cov_mm2, rtol=0, atol=1e-12)
    else:
        assert back.cov_mm2 is None


def test_from_rows_reports_missing_key() -> None:
    with pytest.raises(ValueError, match="row 0 lacks z_mm"):
        PointTable.from_rows([{"revolution": 0, "azimuth_index": 0, "marker_id": 1, "x_mm": 0, "y_mm": 0}])
    assert len(PointTable.from_rows([])) == 0
