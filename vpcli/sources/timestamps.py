"""Tables of capture times for image folders: KITTI times.txt, TUM rgb.txt, OpenBot rgbFrames.txt.

A table maps a frame to a time. It is CSV (commas) or whitespace-separated; lines starting
with ``#`` and empty lines are skipped; the first line is a header when its first field is
not a number. Columns:

- one column: the time of each frame, in the frames' order (KITTI ``times.txt``);
- two or more: a time column and a frame column. A header names them (``time``,
  ``timestamp``, ``stamp``, ``t`` for the time; ``frame``, ``file``, ``filename``, ``image``,
  ``name``, ``index`` for the frame); without one, the first column is the time and the
  second the frame (TUM ``rgb.txt``: ``timestamp filename``).

A frame is a number (the number in an image's file name, or its position when the names carry
none) or a file name (matched by its last path component, with or without the extension).

The unit is stated by the header (``timestamp[ns]``, ``time_s``, ``t (ms)``, ``stamp_us``)
or else detected: numbers written with a decimal point or an exponent are seconds, whole
numbers are nanoseconds.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

from vpcli.errors import InputError

UNIT_NS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
TIME_NAMES = ("timestamp", "time", "stamp", "t", "times", "ts")
FRAME_NAMES = ("frame", "frames", "file", "filename", "image", "name", "index", "frame_index")
_UNIT_IN_NAME = re.compile(r"(?:\[(\w+)\]|\((\w+)\)|_(s|ms|us|ns|sec|secs|seconds)$)")
_UNIT_WORDS = {"sec": "s", "secs": "s", "seconds": "s", "µs": "us", "usec": "us", "nsec": "ns"}


@dataclass(frozen=True)
class TimeTable:
    """The rows of a table of capture times."""

    times_ns: list[int]
    frames: list[str] | None
    """The frame of each row as written (a number or a file name), or None: rows in order."""
    unit: str
    """``s``, ``ms``, ``us`` or ``ns``."""
    unit_rule: str
    """How the unit was found: ``header`` or ``detected``."""
    path: Path

    def __len__(self) -> int:
        """Return the number of rows."""
        return len(self.times_ns)


def _split(line: str) -> list[str]:
    """Split a line on commas, or on whitespace when it has none."""
    if "," in line:
        return [f.strip() for f in line.split(",")]
    return line.split()


def _is_number(text: str) -> bool:
    """Return True for a decimal number (integer, decimal point or exponent)."""
    try:
        Decimal(text)
    except InvalidOperation:
        return False
    return True


def _name_and_unit(field: str) -> tuple[str, str | None]:
    """Split a header field such as ``timestamp[ns]`` into ``timestamp`` and ``ns``."""
    text = field.strip().lower()
    match = _UNIT_IN_NAME.search(text)
    if match is None:
        return text, None
    unit = next(g for g in match.groups() if g)
    unit = _UNIT_WORDS.get(unit, unit)
    name = text[: match.start()].strip(" _")
    return name, unit if unit in UNIT_NS else None


def _columns(
    header: list[str] | None, width: int, path: Path
) -> tuple[int, int | None, str | None]:
    """Return the time column, the frame column (None: rows in order) and the stated unit."""
    if header is None:
        return 0, (1 if width > 1 else None), None
    named = [_name_and_unit(h) for h in header]
    time_col = next((i for i, (n, _) in enumerate(named) if n in TIME_NAMES), None)
    frame_col = next((i for i, (n, _) in enumerate(named) if n in FRAME_NAMES), None)
    if time_col is None:
        time_col = next((i for i, (_, u) in enumerate(named) if u is not None), None)
    if time_col is None:
        raise InputError(
            f"{path}: no time column in the header {','.join(header)!r}; name it timestamp "
            "or time (with its unit, e.g. timestamp[ns])"
        )
    if frame_col is None and width > 1:
        frame_col = 1 if time_col == 0 else 0
    return time_col, frame_col, named[time_col][1]


def _to_ns(text: str, scale: int) -> int:
    """Return a time in nanoseconds, exactly (decimal arithmetic, no float rounding)."""
    return int((Decimal(text) * scale).to_integral_value())


def read_time_table(path: Path) -> TimeTable:
    """Read a table of capture times; raise InputError naming the line of any bad row."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError as exc:
        raise InputError(f"timestamps file not found: {path}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the timestamps file {path}: {exc}") from exc
    rows: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = _split(stripped)
        if not rows and header is None and not _is_number(fields[0]):
            header = fields
            continue
        rows.append((number, fields))
    if not rows:
        raise InputError(f"{path} holds no timestamps")
    width = min(len(f) for _, f in rows)
    time_col, frame_col, unit = _columns(header, width, path)
    values: list[str] = []
    for number, fields in rows:
        if len(fields) <= max(time_col, frame_col or 0):
            raise InputError(f"{path} line {number}: expected {width} fields, got {fields}")
        if not _is_number(fields[time_col]):
            raise InputError(f"{path} line {number}: {fields[time_col]!r} is not a time")
        values.append(fields[time_col])
    rule = "header"
    if unit is None:
        rule = "detected"
        unit = "s" if any(("." in v or "e" in v.lower()) for v in values) else "ns"
    scale = UNIT_NS[unit]
    frames = [fields[frame_col] for _, fields in rows] if frame_col is not None else None
    return TimeTable([_to_ns(v, scale) for v in values], frames, unit, rule, path)
