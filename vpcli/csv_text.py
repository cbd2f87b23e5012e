"""The one CSV writer of vpcli: the ``csv`` module with a fixed format per column.

Every CSV vpcli writes (the control series, the simulator's trajectory, trials and mask
index, ``evaluation.csv``, ``batch.csv``) is a :class:`CsvTable`: a header of column names,
then one line a row, fields quoted by the ``csv`` module where they need it, and each value
formatted by its column's :data:`Format`. ``None`` is an empty field and a ``bool`` is
``1`` or ``0`` in every column.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

Format = Callable[[Any], str]
"""Formats one value that is neither None nor a bool."""

FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
"""A text field starting with one of these is run as a formula by spreadsheets."""


def neutralise(text: str) -> str:
    """Return a text field that spreadsheets show as text, never run as a formula."""
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def plain(value: Any) -> str:
    """Format a value as ``str`` does (integers, text, names)."""
    return str(value)


def safe_text(value: Any) -> str:
    """Format a text value neutralised against spreadsheet formulas."""
    return neutralise(str(value))


def field_names(record: type) -> tuple[str, ...]:
    """Return the field names of a dataclass, in order (the columns of its table)."""
    return tuple(f.name for f in fields(record))


def fixed(decimals: int) -> Format:
    """Return the format of a float with a fixed number of decimals (``1.500000``)."""
    spec = f".{decimals}f"
    return lambda value: format(float(value), spec)


def significant(digits: int) -> Format:
    """Return the format of a float with at most ``digits`` significant digits (``1.5``, ``2``)."""
    spec = f".{digits}g"
    return lambda value: format(float(value), spec)


def format_float(value: Any) -> str:
    """Format a float with 9 significant digits, always recognisably a float (``0.0``, ``3.0``)."""
    v = float(value)
    if v == 0.0:
        return "0.0"  # also -0.0
    if not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    text = f"{v:.9g}"
    return text if any(ch in text for ch in ".e") else text + ".0"


@dataclass(frozen=True)
class CsvTable:
    """A CSV layout: the columns in order, each with the format of its values."""

    columns: tuple[tuple[str, Format], ...]

    @classmethod
    def of(cls, names: Iterable[str], formats: Mapping[str, Format] | None = None) -> CsvTable:
        """Return the table of these columns: ``formats`` by name, :func:`plain` the others."""
        given = formats or {}
        unknown = set(given) - set(names := tuple(names))
        if unknown:
            raise ValueError(f"formats for unknown columns {sorted(unknown)}")
        return cls(tuple((name, given.get(name, plain)) for name in names))

    @property
    def names(self) -> tuple[str, ...]:
        """The column names, in order."""
        return tuple(name for name, _ in self.columns)

    def header(self) -> str:
        """Return the header line."""
        return _line(self.names)

    def line(self, values: Sequence[Any] | Mapping[str, Any]) -> str:
        """Return one row's line; a mapping is read by column name (absent: empty)."""
        if isinstance(values, Mapping):
            values = [values.get(name) for name in self.names]
        if len(values) != len(self.columns):
            raise ValueError(f"{len(values)} values for {len(self.columns)} columns")
        return _line(_cell(v, fmt) for v, (_, fmt) in zip(values, self.columns, strict=True))

    def text(self, rows: Iterable[Sequence[Any] | Mapping[str, Any]]) -> str:
        """Return the whole file: the header and one line a row."""
        return self.header() + "".join(self.line(row) for row in rows)


def _cell(value: Any, fmt: Format) -> str:
    """Format one value: None empty, a bool 1 or 0, anything else by its column's format."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    return fmt(value)


def _line(fields: Iterable[str]) -> str:
    """Return one CSV line, quoted by the ``csv`` module where a field needs it."""
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(fields)
    return out.getvalue()
