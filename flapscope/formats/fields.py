"""Typed field access on parsed JSON that records every problem instead of stopping at the first."""

from __future__ import annotations

import json
import math
from typing import Any

from flapscope.formats.bundle import check_relative_path
from flapscope.formats.errors import FormatError, FormatIssue

_MISSING = object()


def _type_name(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


class Fields:
    """Reads fields of one JSON file, collecting a :class:`FormatIssue` for each problem.

    Getters return a placeholder value after recording a problem, so that parsing goes on
    and every problem of the file is reported at once; :meth:`raise_if_any` ends it.
    """

    def __init__(self, file: str) -> None:
        self.file = file
        self.issues: list[FormatIssue] = []

    def problem(self, field: str, message: str) -> None:
        self.issues.append(FormatIssue(self.file, field, message))

    def raise_if_any(self) -> None:
        if self.issues:
            raise FormatError(self.issues)

    @staticmethod
    def join(where: str, key: str | int) -> str:
        if isinstance(key, int):
            return f"{where}[{key}]"
        return f"{where}.{key}" if where else key

    def _get(self, obj: dict[str, Any], key: str, where: str, required: bool) -> Any:
        if key not in obj:
            if required:
                self.problem(self.join(where, key), "is required but missing")
            return _MISSING
        return obj[key]

    def object(
        self, obj: dict[str, Any], key: str, where: str = "", *, required: bool = True
    ) -> dict[str, Any] | None:
        value = self._get(obj, key, where, required)
        if value is _MISSING or (value is None and not required):
            return None
        if not isinstance(value, dict):
            self.problem(self.join(where, key), f"must be an object, not {_type_name(value)}")
            return None
        return value

    def array(self, obj: dict[str, Any], key: str, where: str = "") -> list[Any] | None:
        value = self._get(obj, key, where, True)
        if value is _MISSING:
            return None
        if not isinstance(value, list):
            self.problem(self.join(where, key), f"must be an array, not {_type_name(value)}")
            return None
        return value

    def string(
        self,
        obj: dict[str, Any],
        key: str,
        where: str = "",
        *,
        required: bool = True,
        choices: tuple[str, ...] | None = None,
    ) -> str | None:
        value = self._get(obj, key, where, required)
        if value is _MISSING or (value is None and not required):
            return None
        field = self.join(where, key)
        if not isinstance(value, str):
            self.problem(field, f"must be a string, not {_type_name(value)}")
            return None
        if choices is not None and value not in choices:
            allowed = ", ".join(repr(c) for c in choices)
            self.problem(field, f"{value!r} is not one of {allowed}")
            return None
        return value

    def boolean(
        self, obj: dict[str, Any], key: str, where: str = "", *, required: bool = True
    ) -> bool | None:
        value = self._get(obj, key, where, required)
        if value is _MISSING or (value is None and not required):
            return None
        if not isinstance(value, bool):
            self.problem(self.join(where, key), f"must be true or false, not {_type_name(value)}")
            return None
        return value

    def number(
        self,
        obj: dict[str, Any],
        key: str,
        where: str = "",
        *,
        required: bool = True,
        minimum: float | None = None,
        exclusive_minimum: float | None = None,
        maximum: float | None = None,
    ) -> float | None:
        value = self._get(obj, key, where, required)
        if value is _MISSING or (value is None and not required):
            return None
        return self.check_number(
            value,
            self.join(where, key),
            minimum=minimum,
            exclusive_minimum=exclusive_minimum,
            maximum=maximum,
        )

    def check_number(
        self,
        value: Any,
        field: str,
        *,
        minimum: float | None = None,
        exclusive_minimum: float | None = None,
        maximum: float | None = None,
    ) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.problem(field, f"must be a number, not {_type_name(value)}")
            return None
        x = float(value)
        if not math.isfinite(x):
            self.problem(field, f"must be finite, not {value!r}")
            return None
        if minimum is not None and x < minimum:
            self.problem(field, f"{value!r} is less than {minimum:g}")
            return None
        if exclusive_minimum is not None and x <= exclusive_minimum:
            self.problem(field, f"{value!r} must be greater than {exclusive_minimum:g}")
            return None
        if maximum is not None and x > maximum:
            self.problem(field, f"{value!r} is greater than {maximum:g}")
            return None
        return x

    def integer(
        self,
        obj: dict[str, Any],
        key: str,
        where: str = "",
        *,
        required: bool = True,
        minimum: int | None = None,
    ) -> int | None:
        value = self._get(obj, key, where, required)
        if value is _MISSING or (value is None and not required):
            return None
        field = self.join(where, key)
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                self.problem(field, f"must be an integer, not {_type_name(value)}")
                return None
        if minimum is not None and value < minimum:
            self.problem(field, f"{value!r} is less than {minimum}")
            return None
        return int(value)

    def matrix(
        self, obj: dict[str, Any], key: str, where: str, rows: int, cols: int
    ) -> tuple[tuple[float, ...], ...] | None:
        value = self._get(obj, key, where, True)
        if value is _MISSING:
            return None
        field = self.join(where, key)
        shape_ok = (
            isinstance(value, list)
            and len(value) == rows
            and all(isinstance(r, list) and len(r) == cols for r in value)
        )
        if not shape_ok:
            self.problem(field, f"must be a {rows} x {cols} array of numbers")
            return None
        out: list[tuple[float, ...]] = []
        for i, row in enumerate(value):
            cells = [self.check_number(v, f"{field}[{i}][{j}]") for j, v in enumerate(row)]
            if any(c is None for c in cells):
                return None
            out.append(tuple(c for c in cells if c is not None))
        return tuple(out)

    def vector(
        self,
        obj: dict[str, Any],
        key: str,
        where: str,
        lengths: tuple[int, ...],
    ) -> tuple[float, ...] | None:
        value = self._get(obj, key, where, True)
        if value is _MISSING:
            return None
        field = self.join(where, key)
        if not isinstance(value, list) or len(value) not in lengths:
            allowed = " or ".join(str(n) for n in lengths)
            self.problem(field, f"must be an array of {allowed} numbers")
            return None
        cells = [self.check_number(v, f"{field}[{i}]") for i, v in enumerate(value)]
        if any(c is None for c in cells):
            return None
        return tuple(c for c in cells if c is not None)

    def format_tag(self, obj: dict[str, Any], expected: str) -> None:
        value = self._get(obj, "format", "", True)
        if value is _MISSING:
            return
        if value != expected:
            kind = expected.rsplit("/", 1)[0]
            if isinstance(value, str) and value.startswith(kind + "/"):
                self.problem("format", f"version {value!r} is not supported; expected {expected!r}")
            else:
                self.problem("format", f"{value!r} is not {expected!r}")

    def path(self, obj: dict[str, Any], key: str, where: str = "") -> str | None:
        value = self.string(obj, key, where)
        if value is None:
            return None
        reason = check_relative_path(value)
        if reason is not None:
            self.problem(self.join(where, key), reason)
            return None
        return value


def load_json_object(data: bytes, file: str) -> dict[str, Any]:
    """Parse ``data`` as a UTF-8 JSON object, or raise a FormatError naming ``file``."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError.single(file, "", f"is not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError.single(
            file, "", f"is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc
    if not isinstance(value, dict):
        raise FormatError.single(file, "", f"must hold a JSON object, not {_type_name(value)}")
    return value
