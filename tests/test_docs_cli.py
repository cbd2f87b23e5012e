"""docs/cli.md names exactly the options of each command, as ``vpcli COMMAND --help`` has them."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer.main

from vpcli.cli import app

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
COMMANDS = ("analyze", "batch", "export", "info", "simulate", "evaluate")
OPTION = re.compile(r"(?<![\w-])(--?[a-zA-Z][\w-]*)")
"""An option in a code span: ``--out``, ``-o``, ``--no-rrd`` (not ``x-y`` nor ``-1``)."""


def sections(text: str) -> dict[str, str]:
    """Return the text of each ``## `vpcli COMMAND ...``` section, without code blocks."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.MULTILINE | re.DOTALL)
    out: dict[str, str] = {}
    for part in re.split(r"^## ", text, flags=re.MULTILINE)[1:]:
        head = re.match(r"`vpcli (\w+)", part)
        if head:
            out[head.group(1)] = part
    return out


def documented_options(command: str, section: str) -> set[str]:
    """Return the options named in the code spans of a section.

    A span that starts with another command (``analyze --layers`` in the section of
    evaluate) names that command's options and is left out.
    """
    found = set()
    for span in re.findall(r"`([^`\n]+)`", section):
        words = span.removeprefix("vpcli ").split()
        if words and words[0] in COMMANDS and words[0] != command:
            continue
        found.update(OPTION.findall(span))
    return found


def help_options(command: str) -> set[str]:
    """Return every option name of a command, as its --help lists them (without -h/--help)."""
    group = typer.main.get_command(app)
    cmd = group.commands[command]  # type: ignore[attr-defined]
    names: set[str] = set()
    for param in cmd.params:
        if param.param_type_name == "option" and not param.hidden:
            names.update(param.opts)
            names.update(param.secondary_opts)
    return names - {"-h", "--help"}


@pytest.mark.parametrize("command", COMMANDS)
def test_cli_md_names_exactly_the_options_of_each_command(command: str) -> None:
    docs = sections(DOC.read_text(encoding="utf-8"))
    assert command in docs, f"docs/cli.md has no section for vpcli {command}"
    documented = documented_options(command, docs[command])
    existing = help_options(command)
    extra, missing = sorted(documented - existing), sorted(existing - documented)
    assert not extra, f"documented but not options of vpcli {command}: {extra}"
    assert not missing, f"options of vpcli {command} not in docs/cli.md: {missing}"


def test_the_help_lists_the_options_the_test_reads() -> None:
    """The options read above are the ones --help prints (a hidden one would not be)."""
    from typer.testing import CliRunner

    text = CliRunner().invoke(app, ["analyze", "--help"]).stdout
    for option in help_options("analyze"):
        assert re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", text), option
