"""``vpcli batch``: ``vpcli analyze`` over many inputs, in parallel, resumable, with a table."""

from __future__ import annotations

import inspect
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from vpcli.commands import analyze
from vpcli.commands.common import (
    OUTPUTS_PANEL,
    ForceOption,
    QuietOption,
    command_errors,
    recorded_command,
)

RUN = "Batch"

# analyze's own options that batch replaces: its inputs, --out, --force and --quiet.
_REPLACED = {"inputs", "out", "force", "quiet"}


def _batch(
    inputs: Annotated[
        list[str] | None,
        typer.Argument(
            help="Videos, MCAP logs, image folders, rosbag2 folders, folders of these, or "
            "quoted globs; each is one run.",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help="Folder of the run folders and batch.csv.",
            rich_help_panel=OUTPUTS_PANEL,
        ),
    ] = Path("runs"),
    from_list: Annotated[
        Path | None,
        typer.Option(
            "--from-list", help="A file of inputs, one a line (# comments).", rich_help_panel=RUN
        ),
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            "-j",
            help="Runs at once, each in its own process (default: the usable cores).",
            rich_help_panel=RUN,
        ),
    ] = None,
    threads: Annotated[
        int | None,
        typer.Option(
            "--threads",
            help="OpenCV and decoder threads per run (default: 1 with several jobs or on Dask).",
            rich_help_panel=RUN,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            envvar="DASK_SCHEDULER_ADDRESS",
            help="Send the runs to this Dask scheduler (tcp://host:port).",
            rich_help_panel=RUN,
        ),
    ] = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
    **shared: Any,
) -> None:
    """Analyse many inputs, one run folder each, on every core or a Dask cluster; resumable."""
    from vpcli.batch import BatchOptions, RunSettings, run_batch
    from vpcli.commands.progress import progress_enabled

    params, selection, source, camera = analyze.run_settings(shared)
    settings = RunSettings(
        params,
        selection,
        source,
        layers=shared["layers"],
        rrd=shared["rrd"],
        camera=camera,
        outputs=analyze.output_options(shared),
    )
    options = BatchOptions(
        out=out,
        jobs=jobs,
        threads=threads,
        scheduler=scheduler or None,
        force=force,
        progress=progress_enabled(quiet),
        command=recorded_command(sys.argv),
    )
    outcome = run_batch(list(inputs or []), settings, options, from_list=from_list)
    if not quiet:
        typer.echo(outcome.summary)
    if outcome.exit_code:
        raise typer.Exit(outcome.exit_code)


def _signature() -> inspect.Signature:
    """Return batch's own options followed by analyze's input, selection and pipeline options."""
    own = [
        p
        for p in inspect.signature(_batch, eval_str=True).parameters.values()
        if p.kind is not inspect.Parameter.VAR_KEYWORD
    ]
    shared = [
        p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
        for name, p in inspect.signature(analyze.analyze, eval_str=True).parameters.items()
        if name not in _REPLACED
    ]
    return inspect.Signature([*own, *shared])


@command_errors
def batch(**values: Any) -> None:
    """Analyse many inputs, one run folder each, on every core or a Dask cluster; resumable."""
    _batch(**values)


batch.__signature__ = _signature()  # type: ignore[attr-defined]
batch.__annotations__ = {p.name: p.annotation for p in batch.__signature__.parameters.values()}  # type: ignore[attr-defined]
