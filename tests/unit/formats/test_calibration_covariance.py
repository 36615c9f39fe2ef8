"""calibration.json's optional ``covariance`` and ``std`` (docs/calibration.md): read,
written back unchanged, absent from files that do not have them, and each problem named."""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np
import pytest
from support.formats import CALIBRATION

from flapscope.formats import FormatError, parse_calibration
from flapscope.formats.models import ParameterCovariance

NAMES = ["T.x", "T.y", "T.z"]
MATRIX = [[0.04, 0.001, -0.002], [0.001, 0.09, 0.0], [-0.002, 0.0, 0.25]]


def with_covariance(**extra: Any) -> dict[str, Any]:
    doc = copy.deepcopy(CALIBRATION)
    doc["covariance"] = {"parameters": list(NAMES), "matrix": copy.deepcopy(MATRIX)}
    doc["std"] = {"T.x": 0.2, "T.y": 0.3, "T.z": 0.5}
    doc.update(extra)
    return doc


def issues(doc: dict[str, Any]) -> list[str]:
    with pytest.raises(FormatError) as exc:
        parse_calibration(doc, "calibration.json")
    return [str(i) for i in exc.value.issues]


def test_a_file_without_them_reads_and_writes_without_them() -> None:
    cal = parse_calibration(CALIBRATION, "calibration.json")
    assert cal.covariance is None and cal.std is None and cal.parameter_std == {}
    assert "covariance" not in cal.to_dict() and "std" not in cal.to_dict()


def test_covariance_and_std_round_trip_through_json() -> None:
    doc = with_covariance()
    cal = parse_calibration(json.loads(json.dumps(doc)), "calibration.json")
    assert isinstance(cal.covariance, ParameterCovariance)
    assert cal.covariance.parameters == tuple(NAMES)
    np.testing.assert_array_equal(cal.covariance.array, MATRIX)
    assert cal.parameter_std == {"T.x": 0.2, "T.y": 0.3, "T.z": 0.5}
    assert cal.to_dict() == doc
    assert parse_calibration(cal.to_dict(), "x") == cal


def test_std_alone_or_covariance_alone_is_enough() -> None:
    only_std = copy.deepcopy(CALIBRATION) | {"std": {"left.fx": 0.3}}
    assert parse_calibration(only_std, "c").parameter_std == {"left.fx": 0.3}
    only_cov = with_covariance()
    del only_cov["std"]
    cal = parse_calibration(only_cov, "c")
    assert cal.std is None
    assert cal.parameter_std == pytest.approx({"T.x": 0.2, "T.y": 0.3, "T.z": 0.5}, rel=1e-12)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"covariance": [1.0]}, "covariance: must be an object, not an array"),
        ({"covariance": {"matrix": MATRIX}}, "covariance.parameters: is required but missing"),
        (
            {"covariance": {"parameters": ["T.x", "T.x", "T.z"], "matrix": MATRIX}},
            "covariance.parameters: names a parameter more than once: T.x",
        ),
        (
            {"covariance": {"parameters": ["T.x", 3, "T.z"], "matrix": MATRIX}},
            "covariance.parameters: must be a non-empty array of parameter names (strings)",
        ),
        (
            {"covariance": {"parameters": NAMES, "matrix": MATRIX[:2]}},
            "covariance.matrix: must be a 3 x 3 array of numbers",
        ),
        (
            {
                "covariance": {
                    "parameters": NAMES,
                    "matrix": [[0.04, 0.01, 0.0], [0.0, 0.09, 0.0], [0.0, 0.0, 0.25]],
                }
            },
            "covariance.matrix: must be symmetric with a non-negative diagonal",
        ),
        (
            {
                "covariance": {
                    "parameters": NAMES,
                    "matrix": [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                }
            },
            "covariance.matrix: is not positive semi-definite (not a covariance)",
        ),
        ({"std": {"T.x": -0.2}}, "std.T.x: -0.2 is less than 0"),
        (
            {"std": {"T.x": 0.25, "T.y": 0.3, "T.z": 0.5}},
            "std.T.x: 0.25 is not the square root of its covariance (0.2)",
        ),
        ({"std": []}, "std: must be a non-empty object of parameter name -> standard deviation"),
    ],
)
def test_each_problem_is_named(change: dict[str, Any], message: str) -> None:
    assert issues(with_covariance(**change)) == [f"calibration.json: {message}"]
