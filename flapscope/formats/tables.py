"""The one table form of every result: named columns with units, and flat rows.

Every result kind that `flapscope process` writes as a CSV (and the platform serves as
one) is a frozen object with ``to_dict``/``from_dict`` (its JSON) and a table form: a
class-level :data:`Table.COLUMNS` list of :class:`Column` (name, unit, one line of
meaning) and :meth:`Table.rows`, one dict a row whose keys are exactly the column names
and whose values are scalars (:data:`Cell`): never a list, a dict or a repr of one.
:func:`flapscope.formats.exports.csv_text` turns any table into its CSV bytes;
``docs/results.md`` is rendered from the same column lists.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, Self, runtime_checkable

#: A table cell: a number, a flag, a text, or None (missing: an empty CSV cell).
Cell = int | float | str | bool | None
Row = dict[str, Cell]

#: The placeholder of a column family: ``a{k}_mm`` is one column per k (modes.csv).
FAMILY = "{k}"


@dataclass(frozen=True)
class Column:
    """One column of a result table.

    name: the CSV header (a name holding ``{k}`` is a family, one column per k, see
    :meth:`expand`); unit: ``mm``, ``deg``, ``px``, ``r/min``, ``1`` (dimensionless), or
    ``""`` for identifiers, counts, flags and texts; description: one line, what a value
    means.
    """

    name: str
    unit: str
    description: str

    @property
    def is_family(self) -> bool:
        return FAMILY in self.name

    def expand(self, ks: Iterable[int]) -> tuple[Column, ...]:
        """The family's columns for each k (``a{k}_mm`` -> ``a0_mm``, ``a1_mm``, ...); itself if not one."""
        if not self.is_family:
            return (self,)
        return tuple(Column(self.name.replace(FAMILY, str(k)), self.unit, self.description) for k in ks)


def expand_columns(columns: Sequence[Column], ks: Iterable[int]) -> tuple[Column, ...]:
    """``columns`` with every family expanded for ``ks``, in place."""
    ks = list(ks)
    return tuple(c for col in columns for c in col.expand(ks))


def column_names(columns: Iterable[Column]) -> tuple[str, ...]:
    return tuple(c.name for c in columns)


@runtime_checkable
class Table(Protocol):
    """A result with one table form.

    KIND: the table's name, also its file's (``flap`` -> ``flap.csv``). COLUMNS: the
    class-level column list (families unexpanded); :meth:`columns` the instance's, with
    families expanded (modes.csv's coefficients follow the fit's order); :meth:`rows`
    flat rows with exactly those keys. ``to_dict`` is the JSON the object is stored as;
    the class's ``from_dict`` rebuilds it.
    """

    KIND: ClassVar[str]
    COLUMNS: ClassVar[tuple[Column, ...]]

    def columns(self) -> tuple[Column, ...]: ...

    def rows(self) -> list[Row]: ...

    def to_dict(self) -> dict[str, Any]: ...

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self: ...


class FixedColumns:
    """Mixin for tables whose columns are the class-level list, no family."""

    COLUMNS: ClassVar[tuple[Column, ...]]

    def columns(self) -> tuple[Column, ...]:
        return self.COLUMNS


def check_row(row: Mapping[str, Any], names: Sequence[str], where: str) -> None:
    """Raise ValueError unless ``row`` has exactly ``names`` as keys and scalar values."""
    if len(row) != len(names) or any(n not in row for n in names):
        extra = sorted(set(row) - set(names))
        missing = [n for n in names if n not in row]
        raise ValueError(f"{where}: a row's keys differ from its columns (extra {extra}, missing {missing})")
    for n in names:
        v = row[n]
        if v is not None and not isinstance(v, int | float | str):
            raise TypeError(f"{where}: column {n!r} holds a {type(v).__name__}, not a scalar")


__all__ = [
    "FAMILY",
    "Cell",
    "Column",
    "FixedColumns",
    "Row",
    "Table",
    "check_row",
    "column_names",
    "expand_columns",
]
