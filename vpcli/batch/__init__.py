"""``vpcli batch``: many inputs, one run folder each, on every core or a Dask cluster."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from vpcli import __version__
from vpcli.batch.engines import run_dask, run_pool, run_serial
from vpcli.batch.plan import RunSettings, Task, expand_inputs, input_bytes, plan_tasks
from vpcli.batch.progress import BatchProgress, estimate_frames
from vpcli.batch.resume import complete_summary, skipped_row
from vpcli.batch.table import summary_text, write_tables
from vpcli.batch.worker import FAILED, INTERRUPTED, NOT_RUN, RunResult
from vpcli.errors import OutputError, UsageError
from vpcli.run import stop_on_signals

__all__ = ["BatchOptions", "BatchOutcome", "RunSettings", "run_batch", "usable_cores"]


MAX_JOBS = 1024
MAX_THREADS = 256


def usable_cores() -> int:
    """Return the number of cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class BatchOptions:
    """How a batch runs: where, how wide, and whether it redoes complete runs."""

    out: Path
    jobs: int | None = None
    threads: int | None = None
    scheduler: str | None = None
    force: bool = False
    progress: bool = False
    command: str = ""

    def validate(self) -> BatchOptions:
        """Raise UsageError on an invalid option; return self."""
        if self.jobs is not None and not 1 <= self.jobs <= MAX_JOBS:
            raise UsageError(f"--jobs must be 1 to {MAX_JOBS}, got {self.jobs}")
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise UsageError(f"--threads must be 1 to {MAX_THREADS}, got {self.threads}")
        return self


@dataclass(frozen=True)
class BatchOutcome:
    """The rows of a finished batch, its exit code and its printed summary."""

    rows: list[RunResult]
    exit_code: int
    summary: str


def default_threads(jobs: int) -> int:
    """Return the threads per job when several run at once: 1 (measured, benchmarks-speed.md)."""
    del jobs
    return 1


def run_batch(
    arguments: Sequence[str],
    settings: RunSettings,
    options: BatchOptions,
    *,
    from_list: Path | None = None,
) -> BatchOutcome:
    """Plan, skip what is complete, run the rest, write batch.csv and batch.json."""
    options.validate()
    started = time.perf_counter()
    tasks = plan_tasks(expand_inputs(arguments, from_list), options.out)
    try:
        options.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write to {options.out}: {exc.strerror or exc}") from None
    skipped: dict[str, RunResult] = {}
    todo: list[Task] = []
    for task in tasks:
        summary = None if options.force else complete_summary(task, settings)
        if summary is not None:
            skipped[task.run] = skipped_row(task, summary)
        else:
            todo.append(task)
    todo.sort(key=lambda t: input_bytes(t.input), reverse=True)  # longest first: no last straggler
    jobs = min(options.jobs or usable_cores(), max(1, len(todo)))
    totals = estimate_frames(todo, settings) if options.progress and todo else None
    with (
        stop_on_signals() as stop,
        BatchProgress(todo, totals, enabled=options.progress) as progress,
    ):
        command = options.command
        if options.scheduler:
            run_dask(
                todo,
                settings,
                command=command,
                monitor=progress,
                stop=stop,
                address=options.scheduler,
                threads=options.threads or default_threads(2),
            )
        elif jobs == 1:
            run_serial(
                todo,
                settings,
                command=command,
                monitor=progress,
                stop=stop,
                threads=options.threads,
            )
        else:
            run_pool(
                todo,
                settings,
                command=command,
                monitor=progress,
                stop=stop,
                jobs=jobs,
                threads=options.threads or default_threads(jobs),
            )
    by_run = {**skipped, **progress.rows}
    rows = [
        by_run.get(t.run) or RunResult(input=t.input.label, run=t.run, status=NOT_RUN)
        for t in tasks
    ]
    elapsed_s = time.perf_counter() - started
    info = {
        "vpcli_version": __version__,
        "command": options.command,
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "engine": f"dask {options.scheduler}" if options.scheduler else f"{jobs} jobs",
        "elapsed_s": elapsed_s,
        "interrupted_by": stop.signal_name or "",
    }
    write_tables(options.out, rows, info)
    text = summary_text(rows, options.out, elapsed_s=elapsed_s)
    return BatchOutcome(rows=rows, exit_code=_exit_code(rows, stop.signal_name), summary=text)


def _exit_code(rows: Sequence[RunResult], signal_name: str | None) -> int:
    """Return 130/143 after a signal, 1 if any run failed, else 0."""
    if signal_name is not None:
        return 143 if signal_name == "SIGTERM" else 130
    if any(r.status in (FAILED, INTERRUPTED, NOT_RUN) for r in rows):
        return 1
    return 0
