"""Problems found in interchange files, each naming the file, the field and what is wrong."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class FormatIssue:
    """One problem in one file: ``file: field: message``."""

    file: str
    field: str
    message: str

    def __str__(self) -> str:
        if self.field:
            return f"{self.file}: {self.field}: {self.message}"
        return f"{self.file}: {self.message}"


class FormatError(ValueError):
    """A file (or a set of files) that does not follow the spec; ``issues`` lists every problem."""

    def __init__(self, issues: Iterable[FormatIssue]) -> None:
        self.issues: tuple[FormatIssue, ...] = tuple(issues)
        super().__init__("\n".join(str(i) for i in self.issues) or "invalid file")

    @classmethod
    def single(cls, file: str, field: str, message: str) -> FormatError:
        return cls([FormatIssue(file, field, message)])
