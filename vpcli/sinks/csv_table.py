"""The control series as CSV: a header row, then one whole row per analysed frame.

The columns and their formats come from :data:`vpcli.sinks.control_series.SERIES`.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any

from vpcli.core.records import FrameResult
from vpcli.csv_text import CsvTable, Format, format_float, plain, safe_text
from vpcli.errors import OutputError
from vpcli.files import PartFileWriter, part_path
from vpcli.sinks.control_series import SERIES, Kind, control_row

_FORMATS: dict[Kind, Format] = {"int": plain, "float": format_float, "str": safe_text}

TABLE = CsvTable(tuple((c.name, _FORMATS[c.kind]) for c in SERIES))
"""The control series as CSV (a public interface): floats always in a float format with 9
significant digits (``0.0``, never ``0``), the optional columns empty when unknown, text
neutralised against spreadsheet formulas."""

HEADER = TABLE.header()


def format_row(row: dict[str, Any]) -> str:
    """Return one CSV line of a control row; optional columns absent from it are empty."""
    return TABLE.line(row)


class CsvRowWriter:
    """Writes control rows to an open text stream."""

    def __init__(self, stream: IO[str]) -> None:
        self._stream = stream
        stream.write(HEADER)

    def write_row(self, row: dict[str, Any]) -> None:
        """Write one row."""
        self._stream.write(format_row(row))


class ControlCsvWriter(PartFileWriter):
    """Context manager writing ``analysis.csv``; the file is complete after every row."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[str] | None = None
        self._rows: CsvRowWriter | None = None
        self.rows = 0

    def __enter__(self) -> ControlCsvWriter:
        """Create the file under its temporary name and write the header."""
        try:
            self._file = part_path(self.path).open("w", encoding="utf-8", newline="")
            self._rows = CsvRowWriter(self._file)
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from None
        return self

    def write(self, result: FrameResult) -> None:
        """Write the row of one analysed frame (flushed, so a stop loses no whole row)."""
        assert self._rows is not None and self._file is not None
        try:
            self._rows.write_row(control_row(result))
            self._file.flush()
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from None
        self.rows += 1

    def _complete(self) -> bool:
        """Close the file."""
        if self._file is None:
            return False
        f, self._file = self._file, None
        f.close()
        return True
