"""Command-line options made from the parameter table: the flags, and ``--set``."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from enum import Enum
from typing import Annotated, Any

import typer

from vpcli.errors import UsageError
from vpcli.schema import Param, table

Sections = Sequence[tuple[str, type]]

SET_HELP = (
    "Set any parameter: section.key=value, the value as in the TOML file "
    "(--set plane.fill_unseen=false --set 'ground.region=[0.1,0.9,0.6,1.0]'); repeatable; "
    "see docs/parameters.md."
)


def option_name(p: Param) -> str:
    """Return the Python name of a parameter's option: ``--tolerance-rel`` -> tolerance_rel."""
    assert p.spec.flag is not None
    return p.spec.flag.lstrip("-").replace("-", "_")


def flagged(sections: Sections) -> list[tuple[str, Param]]:
    """Return ``(dotted key, parameter)`` for every parameter of the sections with a flag."""
    return [(f"{s}.{p.name}", p) for s, cls in sections for p in table(cls) if p.spec.flag]


def default_text(value: Any) -> str | bool:
    """Return a table default as the help shows it (False: show none)."""
    if value is None:
        return False
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value)
    return str(value)


def _choice_enum(name: str, choices: tuple[Any, ...]) -> type[Enum]:
    """Return a str Enum of a parameter's choices (typer lists them in the help)."""
    return Enum(name, [(str(c), str(c)) for c in choices], type=str)  # type: ignore[return-value]


def _option_type(p: Param) -> Any:
    """Return the type typer parses a parameter's flag as."""
    if p.choices is not None:
        return _choice_enum(option_name(p).title().replace("_", ""), p.choices)
    if p.kind.base is tuple:
        return str
    return p.kind.base


Panels = str | Mapping[str, str]
"""The help panel of the options: one, or by dotted key, else by section, else under ""."""


def _panel(panels: Panels, dotted: str) -> str:
    """Return the help panel of one parameter's option."""
    if isinstance(panels, str):
        return panels
    return panels.get(dotted) or panels.get(dotted.partition(".")[0]) or panels[""]


def table_parameters(sections: Sections, panels: Panels) -> list[inspect.Parameter]:
    """Return the typer options of the flagged parameters, each defaulting to None."""
    out = []
    for dotted, p in flagged(sections):
        assert p.spec.flag is not None
        option = typer.Option(
            p.spec.flag,
            help=p.spec.help,
            show_default=False if p.kind.base is bool else default_text(p.default),
            rich_help_panel=_panel(panels, dotted),
            metavar=p.spec.metavar,
        )
        if p.kind.base is bool:
            # a switch that turns the parameter on; the table's default is off
            assert p.default is False, f"{dotted}: a flag can only turn a parameter on"
            annotation: Any = Annotated[bool, option]
        else:
            annotation = Annotated[_option_type(p) | None, option]
        default = False if p.kind.base is bool else None
        kind = inspect.Parameter.POSITIONAL_OR_KEYWORD
        out.append(inspect.Parameter(option_name(p), kind, default=default, annotation=annotation))
    return out


def add_table_options(
    func: Callable[..., Any], sections: Sections, panels: Panels, *, before: str | None = None
) -> None:
    """Give a command (declared with ``**table_values``) the flags of the table's parameters.

    They come after its own options, or before the one named ``before``.
    """
    own = [
        p
        for p in inspect.signature(func, eval_str=True).parameters.values()
        if p.kind is not inspect.Parameter.VAR_KEYWORD
    ]
    at = next((i for i, p in enumerate(own) if p.name == before), len(own))
    new = table_parameters(sections, panels)
    signature = inspect.Signature([*own[:at], *new, *own[at:]])
    func.__signature__ = signature  # type: ignore[attr-defined]
    func.__annotations__ = {p.name: p.annotation for p in signature.parameters.values()}


def flag_overrides(values: Mapping[str, Any], sections: Sections) -> dict[str, Any]:
    """Return ``{dotted key: value}`` of the table's flags given on the command line."""
    out: dict[str, Any] = {}
    for dotted, p in flagged(sections):
        value = values.get(option_name(p))
        if value is None or value is False:  # not given (a switch is off unless given)
            continue
        if isinstance(value, Enum):
            value = value.value
        if p.kind.base is tuple and isinstance(value, str):
            value = _split(value, p)
        out[dotted] = value
    return out


def _split(text: str, p: Param) -> list[Any]:
    """Parse a comma-separated flag value (``--roi 0,300,960,240``) into a list."""
    item = p.kind.item or float
    count = "" if p.kind.length is None else f"{p.kind.length} "
    noun = "integers" if item is int else "numbers"
    shape = p.spec.metavar or "a list"
    wanted = f"{p.spec.flag} must be {shape}: {count}{noun} separated by commas"
    parts = text.replace(" ", "").split(",")
    try:
        values = [item(v) for v in parts]
    except ValueError:
        raise UsageError(f"{wanted}, got {text!r}") from None
    if p.kind.length is not None and len(values) != p.kind.length:
        raise UsageError(f"{wanted}, got {text!r}")
    return values
