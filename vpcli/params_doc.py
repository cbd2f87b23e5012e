"""Write the tables of docs/parameters.md from the parameter table.

``python -m vpcli.params_doc`` rewrites every block between ``<!-- BEGIN TABLE section -->``
and ``<!-- END TABLE -->`` of docs/parameters.md; ``--check`` only says whether it is up to
date (exit 1 when not). The prose around the blocks is written by hand.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

from vpcli.config import SECTIONS, SIM_SECTIONS, toml_value
from vpcli.schema import Param, number, table

DOC = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"

ALL_SECTIONS: dict[str, type] = dict((*SECTIONS, *SIM_SECTIONS))
"""Every section of the table: the pipeline's (``--config``, ``--set``) and the simulator's."""

BLOCK = re.compile(r"(<!-- BEGIN TABLE (\w+) -->\n).*?(<!-- END TABLE -->)", re.DOTALL)


def default_cell(value: Any) -> str:
    """Return a default as the docs show it: the TOML value, or ``none``."""
    return "none" if value is None else f"`{toml_value(value)}`"


def allowed_cell(p: Param) -> str:
    """Return the allowed values of a parameter in words: choices, a range, a rule."""
    unit = f" {p.spec.unit}" if p.spec.unit else ""
    if p.choices is not None:
        return ", ".join(f"`{c}`" for c in p.choices)
    if p.kind.base is bool:
        return "`true`, `false`"
    if p.spec.allowed:
        return p.spec.allowed + unit
    low, high = p.spec.low, p.spec.high
    if low is not None and high is not None:
        if p.spec.low_open:
            return f"> {number(low)}, ≤ {number(high)}{unit}"
        return f"{number(low)} … {number(high)}{unit}"
    if low is not None:
        return f"≥ {number(low)}{unit}"
    if high is not None:
        return f"≤ {number(high)}{unit}"
    return f"any ({p.spec.unit})" if p.spec.unit else "any"


def render_table(section: str) -> str:
    """Return the Markdown table of one section."""
    rows = ["| key | default | allowed | option | meaning |", "|---|---|---|---|---|"]
    for p in table(ALL_SECTIONS[section]):
        option = f"`{p.spec.flag}`" if p.spec.flag else ""
        meaning = " ".join(t for t in (p.spec.help, p.spec.doc) if t).replace("|", "\\|")
        cells = (f"`{p.name}`", default_cell(p.default), allowed_cell(p), option, meaning)
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def render(text: str) -> str:
    """Return the document with every table block rewritten from the parameter table."""

    def block(match: re.Match[str]) -> str:
        return match.group(1) + render_table(match.group(2)) + match.group(3)

    return BLOCK.sub(block, text)


def main(argv: list[str]) -> int:
    """Rewrite docs/parameters.md (or, with --check, say whether it is up to date)."""
    text = DOC.read_text(encoding="utf-8")
    new = render(text)
    if "--check" in argv:
        if new != text:
            print(f"{DOC} is out of date: run python -m vpcli.params_doc", file=sys.stderr)
            return 1
        return 0
    if new != text:
        DOC.write_text(new, encoding="utf-8")
        print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
