"""Errors a user can act on. Each names the file, the column or row, and what was expected."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any


class PernnError(Exception):
    """Base class: an error the CLI and stage scripts report without a traceback."""


class ConfigError(PernnError):
    """params.yaml is missing a key, has an unknown key or a value of the wrong type."""


class DataError(PernnError):
    """Input data is unusable: names the file, column, how many rows, examples, what was expected.

    >>> str(DataError("a.csv", "values out of range", column="ta_degc", n_rows=2,
    ...               examples=[71.0, 80.5], expected="-50..60"))
    'a.csv: column ta_degc: values out of range (2 rows, e.g. 71.0, 80.5); expected -50..60'
    """

    def __init__(
        self,
        file: str | Path | None,
        problem: str,
        *,
        column: str | None = None,
        n_rows: int | None = None,
        examples: Sequence[Any] | None = None,
        expected: str | None = None,
    ) -> None:
        self.file = str(file) if file is not None else None
        self.problem = problem
        self.column = column
        self.n_rows = n_rows
        self.examples = list(examples) if examples is not None else []
        self.expected = expected
        super().__init__(self._message())

    def _message(self) -> str:
        parts = []
        if self.file:
            parts.append(self.file)
        if self.column:
            parts.append(f"column {self.column}")
        text = ": ".join([*parts, self.problem])
        detail = []
        if self.n_rows is not None:
            detail.append(f"{self.n_rows} row{'s' if self.n_rows != 1 else ''}")
        if self.examples:
            detail.append("e.g. " + ", ".join(str(e) for e in self.examples[:5]))
        if detail:
            text += f" ({', '.join(detail)})"
        if self.expected:
            text += f"; expected {self.expected}"
        return text


class ChecksumError(DataError):
    """A fetched file does not have the sha256 it should."""


class SimulatorError(PernnError):
    """TORCS is missing, misconfigured, hung or crashed."""
