"""The vpcli command line: parse options, then hand over to a command module."""

from __future__ import annotations

import os
from typing import Annotated

import typer

from vpcli import __version__
from vpcli.commands import analyze, batch, evaluate, export, info, simulate
from vpcli.commands.common import configure_logging, debug_enabled
from vpcli.commands.terminal import VpcliCommand, VpcliGroup

app = typer.Typer(
    name="vpcli",
    cls=VpcliGroup,
    help="Robot navigation by visual potential, offline: analyse camera videos and robot logs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)


def _version(value: bool) -> None:
    """Print the version and exit."""
    if value:
        typer.echo(f"vpcli {__version__}")
        raise typer.Exit(0)


@app.callback()
def root(
    ctx: typer.Context,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")
    ] = False,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Log what vpcli does on stderr (info level).")
    ] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug", help="Show tracebacks instead of one-line errors; log at debug level."
        ),
    ] = False,
) -> None:
    """Robot navigation by visual potential, offline."""
    del version  # handled eagerly by its callback
    if debug:
        # the environment carries it to batch workers; restored when the command ends, so
        # that an in-process caller (CliRunner, a notebook) does not keep it
        before = os.environ.get("VPCLI_DEBUG")
        os.environ["VPCLI_DEBUG"] = "1"
        ctx.call_on_close(lambda: _restore_debug(before))
    configure_logging(verbose=verbose, debug=debug or debug_enabled())


def _restore_debug(value: str | None) -> None:
    """Put ``VPCLI_DEBUG`` back as it was before ``--debug`` set it."""
    if value is None:
        os.environ.pop("VPCLI_DEBUG", None)
    else:
        os.environ["VPCLI_DEBUG"] = value


COMMANDS = (
    ("analyze", analyze.analyze, "Analyse a video, image folder or MCAP log."),
    ("batch", batch.batch, "Analyse many inputs on every core or a Dask cluster; resumable."),
    ("export", export.export, "Write an analysis MCAP's control series as CSV."),
    ("info", info.info, "Show what a video, image folder or MCAP log holds."),
    ("simulate", simulate.simulate, "Run the controller in closed loop in a synthetic map."),
    ("evaluate", evaluate.evaluate, "Score the dominant plane against ground-truth masks."),
)
"""Each command, and its one line in ``vpcli --help`` (its docstring says more)."""

for _name, _function, _summary in COMMANDS:
    app.command(_name, cls=VpcliCommand, short_help=_summary)(_function)


def main() -> None:
    """Run the vpcli application (named vpcli in messages, also as ``python -m vpcli``)."""
    app(prog_name="vpcli")
