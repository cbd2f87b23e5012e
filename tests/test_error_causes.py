"""Errors keep their cause (``raise ... from exc``); only the CLI boundary hides it."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vpcli.cli import app
from vpcli.config import load_params
from vpcli.errors import UsageError

PACKAGE = Path(__file__).resolve().parents[1] / "vpcli"


def _boundary(node: ast.Raise) -> bool:
    """Return whether a raise is the CLI's own exit: ``fail(...)`` or a typer exception."""
    call = node.exc
    if not isinstance(call, ast.Call):
        return False
    func = call.func
    if isinstance(func, ast.Name):
        return func.id == "fail"
    return isinstance(func, ast.Attribute) and ast.unparse(func).startswith("typer.")


def test_only_the_cli_boundary_hides_the_cause_of_an_error() -> None:
    hidden = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Raise)
                and isinstance(node.cause, ast.Constant)
                and node.cause.value is None
                and not _boundary(node)
            ):
                hidden.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}")
    assert hidden == []


def test_a_missing_config_file_keeps_its_os_error_as_the_cause(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="config file not found") as info:
        load_params(tmp_path / "missing.toml")
    assert isinstance(info.value.__cause__, FileNotFoundError)


def test_debug_shows_the_cause_and_the_plain_run_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("VPCLI_DEBUG", raising=False)  # --debug sets it; undone after the test
    runner = CliRunner()
    missing = tmp_path / "missing.toml"
    args = ["analyze", str(tmp_path / "x.mp4"), "--config", str(missing)]
    plain = runner.invoke(app, args)
    assert plain.exit_code == 2
    assert "config file not found" in plain.output
    assert "Traceback" not in plain.output
    debug = runner.invoke(app, ["--debug", *args])
    assert isinstance(debug.exception, UsageError)
    assert isinstance(debug.exception.__cause__, FileNotFoundError)


def test_debug_does_not_outlive_the_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("VPCLI_DEBUG", raising=False)
    runner = CliRunner()
    args = ["--debug", "analyze", str(tmp_path / "x.mp4"), "--config", str(tmp_path / "no.toml")]
    result = runner.invoke(app, args)
    assert isinstance(result.exception, UsageError)  # --debug was in force during the run
    assert "VPCLI_DEBUG" not in os.environ
    monkeypatch.setenv("VPCLI_DEBUG", "0")
    runner.invoke(app, args)
    assert os.environ["VPCLI_DEBUG"] == "0"
