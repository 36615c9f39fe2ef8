"""Marker ids for layouts whose ids are not 1..N in radius order (0 is a valid id)."""

from __future__ import annotations

import numpy as np

from flapscope.formats import MarkerSpec
from flapscope.vision.ids import assign_ids


def test_ids_follow_radius_not_numbering_and_zero_is_an_id() -> None:
    radii = [600.0 + 90.0 * k for k in range(6)]
    ids = [7, 0, 3, 12, 5, 1]  # arbitrary, and not increasing with radius
    markers = [MarkerSpec(i, 0, r, 44.0) for i, r in zip(ids, radii, strict=True)]
    axis_point = np.array([10.0, -5.0, 5000.0])
    axis_dir = np.array([0.0, 0.0, 1.0])
    blade = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    # Measured radii 4 mm longer than drawn (a common offset), the 4th marker not seen.
    seen = [0, 1, 2, 4, 5]
    points = np.array([axis_point + (radii[k] + 4.0) * blade for k in seen])
    res = assign_ids(points, axis_point, axis_dir, markers)
    assert res.proven_mask.all()
    assert res.ids.tolist() == [ids[k] for k in seen]
    assert res.missing == (12,)
    assert abs(res.offset_mm - 4.0) < 1e-9


def test_a_point_matching_no_marker_is_not_proven() -> None:
    markers = [MarkerSpec(i + 1, 0, 600.0 + 90.0 * i, 44.0) for i in range(4)]
    axis_point = np.zeros(3)
    axis_dir = np.array([0.0, 0.0, 1.0])
    r = np.array([600.0, 690.0, 735.0, 780.0, 870.0])  # 735: halfway between two markers
    points = np.column_stack([r, np.zeros(5), np.zeros(5)])
    res = assign_ids(points, axis_point, axis_dir, markers)
    assert res.proven_mask.tolist() == [True, True, False, True, True]
    assert res.ids[res.proven_mask].tolist() == [1, 2, 3, 4]
    assert res.unproven == {"extra": 1}
