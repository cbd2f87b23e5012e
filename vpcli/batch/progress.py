"""The batch's one progress bar: frames (when every length is known) or inputs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vpcli.batch.plan import RunSettings, Task
from vpcli.batch.worker import FAILED, NOT_RUN, RunResult
from vpcli.closing import ClosedOnExit
from vpcli.errors import VpcliError


def estimate_frames(tasks: Sequence[Task], settings: RunSettings) -> list[int] | None:
    """Return the frames each run will read, or None when a length is unknown.

    An input that cannot be opened counts 0 (its run fails at once).
    """
    from vpcli.analysis import selected_total
    from vpcli.sources import open_source

    totals = []
    for task in tasks:
        try:
            with open_source([task.input.path], settings.source) as source:
                n = source.estimated_frames()
        except (VpcliError, OSError):
            n = 0
        if n is None:
            return None
        totals.append(selected_total(n, settings.selection))
    return totals


class BatchProgress(ClosedOnExit):
    """Collects the rows and drives the bar (a no-op without a terminal)."""

    def __init__(self, tasks: Sequence[Task], totals: list[int] | None, *, enabled: bool) -> None:
        self.rows: dict[str, RunResult] = {}
        self._totals = {t.run: n for t, n in zip(tasks, totals or [], strict=False)}
        self._in_frames = totals is not None
        self._enabled = enabled
        self._running = 0
        self._done = 0
        self._failed = 0
        self._progress: Any = None
        self._task: Any = None
        self._total = sum(totals) if totals is not None else len(tasks)

    def __enter__(self) -> BatchProgress:
        """Draw the bar."""
        if self._enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            from vpcli.commands.progress import RateColumn

            unit = "frames" if self._in_frames else "inputs"
            self._progress = Progress(
                TextColumn("[bold]batch"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn(unit),
                RateColumn(unit),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                TextColumn("{task.fields[state]}"),
                console=Console(stderr=True),
            )
            self._progress.__enter__()
            self._task = self._progress.add_task("batch", total=self._total, state=self._state())
        return self

    def close(self) -> None:
        """Close the bar."""
        if self._progress is not None:
            self._progress.stop()

    def _state(self) -> str:
        """Return the counts shown beside the bar."""
        return f"{self._done} done, {self._failed} failed, {self._running} running"

    def _update(self, advance: int = 0) -> None:
        """Redraw the counts (and advance the bar)."""
        if self._progress is not None:
            self._progress.update(self._task, advance=advance, state=self._state())

    def frames(self, count: int) -> None:
        """Count frames analysed."""
        if self._in_frames:
            self._update(count)

    def running(self, count: int) -> None:
        """Set the number of runs under way."""
        if count != self._running:
            self._running = count
            self._update()

    def finished(self, row: RunResult) -> None:
        """Record a row; advance the bar past the run's frames (or by one input)."""
        self.rows[row.run] = row
        if row.status == FAILED:
            self._failed += 1
        elif row.status != NOT_RUN:
            self._done += 1
        if self._progress is None:
            return
        if self._in_frames:
            missing = self._totals.get(row.run, 0) - (row.frames_read or 0)
            self._update(max(0, missing))
        else:
            self._update(1)
