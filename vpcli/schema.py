"""The parameter table's machinery: per-field metadata, one coercer and one validator.

A parameter record is a frozen dataclass whose fields are declared with :func:`param`:
type (the annotation), default, range or choices, unit, command-line flag and help in
one place. :func:`set_values` puts TOML or command-line values on a record (names and
types checked), :func:`check` validates a record (types, choices, ranges, rules), and
:func:`table` lists the fields for the command line and ``docs/parameters.md``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal, TypeVar, get_args, get_origin

from vpcli.errors import UsageError

T = TypeVar("T")

SPEC_KEY = "vpcli.param"
"""The key of a field's :class:`Spec` in its ``dataclasses.field`` metadata."""


@dataclass(frozen=True)
class Spec:
    """What the table says of one parameter besides its name, type and default."""

    help: str
    doc: str = ""
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[Any, ...] | None = None
    flag: str | None = None
    metavar: str | None = None
    rule: Callable[[Any], str | None] | None = None
    """A check beyond the range: returns why a value is invalid, or None."""
    allowed: str = ""
    """What ``rule`` allows, in words, for the docs."""


def param(
    default: Any,
    help: str,
    *,
    doc: str = "",
    unit: str = "",
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    choices: tuple[Any, ...] | None = None,
    flag: str | None = None,
    metavar: str | None = None,
    rule: Callable[[Any], str | None] | None = None,
    allowed: str = "",
) -> Any:
    """Declare a parameter field: its default and what the table says of it."""
    spec = Spec(help, doc, unit, low, high, low_open, choices, flag, metavar, rule, allowed)
    return dataclasses.field(default=default, metadata={SPEC_KEY: spec})


@dataclass(frozen=True)
class Kind:
    """The shape of a field's type: a scalar, a fixed-length tuple, optional or not."""

    base: type
    optional: bool = False
    choices: tuple[Any, ...] | None = None
    item: type | None = None
    length: int | None = None


@dataclass(frozen=True)
class Param:
    """One row of the table: a field's name, kind, default and spec."""

    name: str
    kind: Kind
    default: Any
    spec: Spec

    @property
    def choices(self) -> tuple[Any, ...] | None:
        """The allowed values, from the spec or a Literal type."""
        return self.spec.choices or self.kind.choices


def kind_of(annotation: Any) -> Kind:
    """Return the kind of a resolved type annotation."""
    optional = False
    if get_origin(annotation) in (typing.Union, types.UnionType):
        rest = [a for a in get_args(annotation) if a is not type(None)]
        optional = len(rest) < len(get_args(annotation))
        annotation = rest[0]
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Literal:
        return Kind(type(args[0]), optional, tuple(args))
    if origin is tuple:
        length = None if len(args) == 2 and args[1] is Ellipsis else len(args)
        return Kind(tuple, optional, item=args[0], length=length)
    return Kind(annotation, optional)


@cache
def table(cls: type) -> tuple[Param, ...]:
    """Return the parameters of a record class, in field order."""
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(SPEC_KEY)
        if spec is None:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with param()")
        rows.append(Param(f.name, kind_of(hints[f.name]), f.default, spec))
    return tuple(rows)


def lookup(cls: type, key: str, section: str | None) -> Param:
    """Return the parameter ``key`` of a record class; raise UsageError when unknown."""
    for p in table(cls):
        if p.name == key:
            return p
    known = ", ".join(p.name for p in table(cls))
    where = f" in [{section}]" if section else ""
    raise UsageError(f"unknown parameter {_name(section, key)}{where}; known: {known}")


def set_values(record: T, values: Mapping[str, Any], *, section: str | None) -> T:
    """Return a copy of a record with TOML or command-line values set, names and types checked."""
    changes = {}
    for key, value in values.items():
        p = lookup(type(record), key, section)
        changes[key] = coerce(p, value, _name(section, key))
    return dataclasses.replace(record, **changes)  # type: ignore[type-var]


def coerce(p: Param, value: Any, name: str) -> Any:
    """Return a value converted to a parameter's type; raise UsageError naming it."""
    reason = _type_error(p.kind, value)
    if reason is not None:
        raise UsageError(f"{name} must be {reason}, got {value!r}")
    if value is None:
        return None
    if p.kind.base is tuple:
        item = p.kind.item or float
        return tuple(item(v) for v in value)
    return p.kind.base(value)


def check(record: T, section: str | None) -> T:
    """Raise UsageError when a field of a record is of the wrong type or out of range."""
    cls: type = type(record)
    for p in table(cls):
        value = getattr(record, p.name)
        name = _name(section, p.name) if section is not None else (p.spec.flag or p.name)
        reason = _type_error(p.kind, value)
        if reason is not None:
            raise UsageError(f"{name} must be {reason}, got {value!r}")
        if value is None:
            continue
        choices = p.choices
        if choices is not None and value not in choices:
            raise UsageError(f"{name} = {value!r} is not one of: {', '.join(map(str, choices))}")
        if not _in_range(value, p.spec):
            raise UsageError(f"{name} = {value!r} is out of range: must be {bounds(p.spec)}")
        why = p.spec.rule(value) if p.spec.rule is not None else None
        if why is not None:
            raise UsageError(f"{name} = {show(value)} is invalid: {why}")
    return record


def bounds(spec: Spec) -> str:
    """Return a range in words: ``> 0.001 and <= 1000``, ``>= 1``."""
    parts = []
    if spec.low is not None:
        parts.append(f"{'>' if spec.low_open else '>='} {number(spec.low)}")
    if spec.high is not None:
        parts.append(f"<= {number(spec.high)}")
    return " and ".join(parts)


def number(value: float) -> str:
    """Format a bound: integers without a decimal point (1000, not 1000.0)."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def show(value: Any) -> str:
    """Format a value as the TOML file would hold it (tuples as lists)."""
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def _in_range(value: Any, spec: Spec) -> bool:
    """True when a number lies in the spec's range (a value that is not a number: True)."""
    if spec.low is None and spec.high is None:
        return True
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return True
    low_ok = spec.low is None or (value > spec.low if spec.low_open else value >= spec.low)
    high_ok = spec.high is None or value <= spec.high
    return low_ok and high_ok and math.isfinite(value)


def _type_error(kind: Kind, value: Any) -> str | None:
    """Return what a value should be when it is not of a kind (None when it is)."""
    if value is None:
        return None if kind.optional else _WANTED.get(kind.base, "set")
    if kind.base is tuple:
        item = kind.item or float
        count = "" if kind.length is None else f"{kind.length} "
        wanted = f"a list of {count}{_PLURAL[item]}"
        if not isinstance(value, (list, tuple)) or not all(_is(item, v) for v in value):
            return wanted
        return wanted if kind.length is not None and len(value) != kind.length else None
    return None if _is(kind.base, value) else _WANTED.get(kind.base, kind.base.__name__)


def _is(base: type, value: Any) -> bool:
    """True when a value is of a scalar type (an int is a float; a bool is no number)."""
    if base is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if base is int:
        return isinstance(value, int)
    if base is float:
        return isinstance(value, (int, float)) and math.isfinite(value)
    return isinstance(value, base)


_WANTED: dict[type, str] = {
    bool: "true or false",
    int: "an integer",
    float: "a finite number",
    str: "a string",
}
_PLURAL: dict[type, str] = {int: "integers", float: "finite numbers", str: "strings"}


def _name(section: str | None, key: str) -> str:
    """Return the dotted name of a parameter: ``plane.tolerance_px``."""
    return f"{section}.{key}" if section else key
