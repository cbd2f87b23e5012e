"""``vpcli export``: an analysis MCAP back to the CSV that analyze wrote."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path
from typing import Annotated

import typer

from vpcli.commands.common import command_errors
from vpcli.errors import InputError, OutputError, UsageError
from vpcli.files import refuse_overwriting_inputs, write_text_atomic
from vpcli.run_folder import MCAP_NAME, RunFolder


def resolve_mcap(path: Path) -> Path:
    """Return the analysis MCAP named by a file or a run folder."""
    if path.is_dir():
        candidate = path / MCAP_NAME
        if not candidate.is_file():
            raise InputError(f"no {MCAP_NAME} in {path}")
        return candidate
    if not path.exists():
        raise InputError(f"input not found: {path}")
    return path


def run_inputs(mcap: Path) -> list[Path]:
    """The files a command reading ``mcap`` must never write: it, and its run's results."""
    if mcap.name != MCAP_NAME:
        return [mcap]
    return [p for p in RunFolder(mcap.parent).all_files() if p.exists()]


@command_errors
def export(
    analysis: Annotated[
        Path,
        typer.Argument(
            metavar="ANALYSIS",
            help="An analysis MCAP written by vpcli analyze, or its run folder.",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path | None,
        typer.Option(
            "--output",
            "-o",
            help="CSV file to write.",
            show_default="standard output",
            metavar="FILE",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing CSV.")] = False,
) -> None:
    """Turn an analysis MCAP into CSV, identical to the CSV analyze wrote."""
    from vpcli.readers import read_control_rows
    from vpcli.sinks.csv_table import HEADER, format_row

    mcap = resolve_mcap(analysis)
    if output is not None:
        refuse_overwriting_inputs([("--output", output)], run_inputs(mcap))
    else:
        refuse_stdout_onto(run_inputs(mcap))
    rows = read_control_rows(mcap)
    try:
        text = HEADER + "".join(format_row(r) for r in rows)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{analysis}: a /vp/control message lacks a field: {exc}") from None
    if output is None:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    if output.exists() and not output.is_file():
        write_stream(output, text)  # a device or pipe: no temporary name possible
        return
    if output.exists() and not force:
        raise OutputError(f"{output} exists; use --force to overwrite")
    write_text_atomic(output, text)


def refuse_stdout_onto(inputs: list[Path]) -> None:
    """Raise UsageError when standard output is redirected onto an input (``>> RUN/x``)."""
    try:
        out = os.fstat(sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real file behind stdout
        return
    if not stat.S_ISREG(out.st_mode):
        return
    for path in inputs:
        try:
            same = os.path.samestat(out, path.stat())
        except OSError:
            continue
        if same:
            raise UsageError(
                f"standard output is {path}, an input of this command; it is never "
                "overwritten: redirect to another file"
            )


def write_stream(path: Path, text: str) -> None:
    """Write text to a device or pipe, translating OS errors."""
    try:
        with path.open("w", encoding="utf-8") as f:
            f.write(text)
    except OSError as exc:
        raise OutputError.cannot_write(path, exc) from None
