"""The control series: one list of columns drives the CSV, the MCAP fields and their schema."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from vpcli.core.records import FrameResult, Status

Kind = Literal["int", "float", "str"]


@dataclass(frozen=True)
class Column:
    """One column of the control series: name, value kind, meaning, and how to get it."""

    name: str
    kind: Kind
    description: str
    value: Callable[[FrameResult], Any]
    optional: bool = False
    """May be None: an empty CSV cell, null in JSON; older analyses lack the column."""


def _normal(i: int) -> Callable[[FrameResult], float | None]:
    """Return the getter of component i of the ground normal (None when unknown)."""
    return lambda r: None if r.ground_normal is None else r.ground_normal[i]


SERIES: tuple[Column, ...] = (
    Column("frame", "int", "input frame index (0-based)", lambda r: r.frame_index),
    Column(
        "timestamp_ns",
        "int",
        "frame time on the input time base",
        lambda r: r.timestamp_ns,
    ),
    Column(
        "force_x",
        "float",
        "control force, image x (right)",
        lambda r: r.command.force_x,
    ),
    Column(
        "force_y",
        "float",
        "control force, image y (down)",
        lambda r: r.command.force_y,
    ),
    Column(
        "theta_rad",
        "float",
        "angle from the front, CCW positive",
        lambda r: r.command.theta_rad,
    ),
    Column(
        "translation_m",
        "float",
        "T = Tm cos(theta)",
        lambda r: r.command.translation_m,
    ),
    Column(
        "rotation_rad",
        "float",
        "R = Rm sin(theta), CCW positive",
        lambda r: r.command.rotation_rad,
    ),
    Column(
        "plane_fraction",
        "float",
        "fraction of image on the plane",
        lambda r: r.plane_fraction,
    ),
    Column("status", "str", "ok, no_plane or no_motion", lambda r: r.status.value),
    Column(
        "ground_normal_x",
        "float",
        "ground normal towards the camera, camera x (right); null: unknown",
        _normal(0),
        optional=True,
    ),
    Column(
        "ground_normal_y",
        "float",
        "ground normal, camera y (down); -1 under a level camera",
        _normal(1),
        optional=True,
    ),
    Column(
        "ground_normal_z",
        "float",
        "ground normal, camera z (optical axis)",
        _normal(2),
        optional=True,
    ),
    Column(
        "camera_pitch_rad",
        "float",
        "optical axis below the ground plane, positive looking down",
        lambda r: r.camera_pitch_rad,
        optional=True,
    ),
)
"""The columns in order (a public interface): add a column here and every writer has it."""

COLUMNS: tuple[str, ...] = tuple(c.name for c in SERIES)
"""CSV columns and MCAP ``/vp/control`` fields, in order (a public interface)."""

FLOAT_COLUMNS = frozenset(c.name for c in SERIES if c.kind == "float")
"""Columns always written in a float format (``0.0``, never ``0``)."""

OPTIONAL_COLUMNS = frozenset(c.name for c in SERIES if c.optional)
"""Columns that may be empty (CSV) or null (MCAP), and that older analyses lack."""

_JSON_TYPES: dict[Kind, str] = {"int": "integer", "float": "number", "str": "string"}


def json_properties() -> dict[str, Any]:
    """Return the JSON-schema properties of the columns."""
    props: dict[str, Any] = {
        c.name: {
            "type": [_JSON_TYPES[c.kind], "null"] if c.optional else _JSON_TYPES[c.kind],
            "description": c.description,
        }
        for c in SERIES
    }
    props["status"]["enum"] = ["ok", "no_plane", "no_motion"]
    return props


def control_row(result: FrameResult) -> dict[str, Any]:
    """Return the control-series values of one result, keyed by column."""
    return {c.name: c.value(result) for c in SERIES}


STATUS_VALUES: tuple[str, ...] = tuple(s.value for s in Status)
INT_COLUMNS = frozenset(c.name for c in SERIES if c.kind == "int")


def validate_row(row: Any) -> dict[str, Any]:
    """Return a ``/vp/control`` message's fields checked against the schema, or raise ValueError.

    Integers must be JSON integers, numbers finite JSON numbers, the status one of the
    schema's values; the optional columns may be null or absent (older analyses), and
    come back as None. Other tools' messages on the topic are not trusted.
    """
    if not isinstance(row, dict):
        raise ValueError(f"a {type(row).__name__}, not an object")
    missing = [c for c in COLUMNS if c not in row and c not in OPTIONAL_COLUMNS]
    if missing:
        raise ValueError(f"no field {missing[0]!r}")
    for column in COLUMNS:
        value = row.get(column)
        if column in INT_COLUMNS:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{column} = {value!r} is not an integer")
        elif column in FLOAT_COLUMNS:
            if value is None and column in OPTIONAL_COLUMNS:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{column} = {value!r} is not a number")
            if not math.isfinite(value):
                raise ValueError(f"{column} = {value!r} is not a finite number")
        elif value not in STATUS_VALUES:
            raise ValueError(f"status = {value!r} is not one of {', '.join(STATUS_VALUES)}")
    return {c: row.get(c) for c in COLUMNS}
