"""A rich progress bar on stderr with frames/s and ETA, off when quiet or not a terminal."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


class RateColumn(ProgressColumn):
    """Shows the processing rate in frames (or steps) per second."""

    def __init__(self, unit: str) -> None:
        super().__init__()
        self.unit = unit

    def render(self, task: Task) -> Text:
        """Render the current speed."""
        speed = task.finished_speed or task.speed
        return Text("--" if speed is None else f"{speed:,.1f} {self.unit}/s", style="cyan")


def progress_enabled(quiet: bool) -> bool:
    """Return True when a progress bar should be drawn."""
    return not quiet and sys.stderr.isatty()


def _ignore(_n: int) -> None:
    """Advance nothing."""


@contextmanager
def progress_bar(
    description: str, total: int | None, *, enabled: bool, unit: str = "frames"
) -> Iterator[Callable[[int], None]]:
    """Yield a function that advances the bar by n; a no-op when disabled."""
    if not enabled:
        yield _ignore
        return
    console = Console(stderr=True)
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        RateColumn(unit),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(description, total=total)
        yield lambda n: progress.advance(task, n)
