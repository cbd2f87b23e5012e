"""docs/parameters.md lists exactly the parameter table: every key of every section, its default."""

from __future__ import annotations

import re
import tomllib
from dataclasses import fields

from vpcli.config import SECTIONS, SIM_SECTIONS
from vpcli.params_doc import DOC, render


def documented(text: str) -> dict[str, dict[str, str]]:
    """Return ``{section: {key: default cell}}`` of the document's tables."""
    out: dict[str, dict[str, str]] = {}
    current = None
    for line in text.splitlines():
        head = re.match(r"^#+ `\[(\w+)\]`", line)
        if head:
            current = head.group(1)
            out[current] = {}
            continue
        row = re.match(r"^\| `(\w+)` \| ([^|]+) \|", line)
        if row and current is not None:
            out[current][row.group(1)] = row.group(2).strip()
    return out


def parse_default(cell: str) -> object:
    """Read a default cell: a TOML value in backticks, or ``none``."""
    if cell == "none":
        return None
    assert cell.startswith("`") and cell.endswith("`"), cell
    return tomllib.loads(f"v = {cell[1:-1]}")["v"]


def test_every_parameter_is_documented_with_its_default() -> None:
    docs = documented(DOC.read_text(encoding="utf-8"))
    sections = (*SECTIONS, *SIM_SECTIONS)
    assert set(docs) == {name for name, _ in sections}
    for name, cls in sections:
        record = cls()
        expected = {f.name: getattr(record, f.name) for f in fields(cls)}
        assert set(docs[name]) == set(expected), name
        for key, value in expected.items():
            shown = parse_default(docs[name][key])
            wanted = list(value) if isinstance(value, tuple) else value
            assert shown == wanted and type(shown) is type(wanted), f"{name}.{key}: {shown!r}"


def test_the_tables_are_up_to_date_with_the_parameter_table() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert render(text) == text, "run: python -m vpcli.params_doc"
