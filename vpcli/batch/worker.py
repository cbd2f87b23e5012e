"""Running one input of a batch, in this process, a pool worker or a Dask worker."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

from vpcli.batch.plan import RunSettings, Task
from vpcli.errors import Interrupted, VpcliError
from vpcli.run import RunSummary, StopRequest

DONE = "done"
SKIPPED = "skipped"
FAILED = "failed"
INTERRUPTED = "interrupted"
NOT_RUN = "not_run"


@dataclass
class RunResult:
    """One row of batch.csv: what became of one input."""

    input: str
    run: str
    status: str
    exit_code: int | None = None
    frames_read: int | None = None
    frames_analysed: int | None = None
    frames_no_plane: int | None = None
    mean_translation_m: float | None = None
    mean_rotation_rad: float | None = None
    elapsed_s: float | None = None
    error: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Return the row as JSON-ready data."""
        return asdict(self)

    def with_summary(self, summary: RunSummary | dict[str, Any]) -> RunResult:
        """Return the row with the counts of a run summary."""
        data = summary if isinstance(summary, dict) else summary.to_dict()
        return replace(
            self,
            frames_read=data.get("frames_read"),
            frames_analysed=data.get("frames_analysed"),
            frames_no_plane=data.get("frames_no_plane"),
            mean_translation_m=data.get("mean_translation_m"),
            mean_rotation_rad=data.get("mean_rotation_rad"),
        )


def batch_record(task: Task, settings: RunSettings) -> dict[str, Any]:
    """Return what summary.json records for the resume check (``batch`` key)."""
    return {
        "input": task.input.label,
        "input_sha256": task.fingerprint,
        "settings_sha256": settings.key(),
    }


def run_task(
    task: Task,
    settings: RunSettings,
    *,
    command: str,
    stop: StopRequest,
    on_frame: Callable[[], None] | None = None,
) -> RunResult:
    """Analyse one input into its run folder; every error becomes the row's status."""
    from vpcli.analysis import analyze_into
    from vpcli.run_folder import RunFolder
    from vpcli.sources import open_source

    row = RunResult(input=task.input.label, run=task.run, status=DONE, exit_code=0)
    if stop.signal_name is not None:
        return replace(row, status=NOT_RUN, exit_code=None)
    started = time.perf_counter()
    try:
        source = open_source([task.input.path], settings.source)
        summary, error = analyze_into(
            source,
            settings.params,
            settings.selection,
            RunFolder(task.folder),
            force=True,
            layers=settings.layers,
            rrd=settings.rrd,
            command=command,
            camera=settings.camera,
            outputs=settings.outputs,
            stop=stop,
            on_frame=on_frame,
            summary_extra={"batch": batch_record(task, settings)},
        )
    except VpcliError as exc:
        return _failed(row, exc, started)
    except Exception as exc:  # a bug in vpcli: the batch goes on, the row says what
        return replace(
            row,
            status=FAILED,
            exit_code=1,
            error=f"internal error: {type(exc).__name__}: {exc}",
            elapsed_s=time.perf_counter() - started,
        )
    row = replace(row.with_summary(summary), elapsed_s=time.perf_counter() - started)
    if error is None:
        return row
    return _failed(row, error, started)


def _failed(row: RunResult, error: BaseException, started: float) -> RunResult:
    """Return the row of a run stopped by an error (or a signal)."""
    status = INTERRUPTED if isinstance(error, Interrupted) else FAILED
    return replace(
        row,
        status=status,
        exit_code=int(getattr(error, "exit_code", 1)),
        error=str(error),
        elapsed_s=time.perf_counter() - started,
    )


class SharedStop(StopRequest):
    """A stop flag read from a shared signal number; the run also stops if the parent dies."""

    def __init__(self, read: Callable[[], int], parent_pid: int | None = None) -> None:
        self._read = read
        self._parent_pid = parent_pid
        super().__init__()

    @property  # type: ignore[override]
    def signal_name(self) -> str | None:
        """The signal the batch received, if any (SIGTERM if the batch process is gone)."""
        signum = self._read()
        if signum:
            return signal.Signals(signum).name
        if self._parent_pid is not None and os.getppid() != self._parent_pid:
            return "SIGTERM"
        return None

    @signal_name.setter
    def signal_name(self, _value: str | None) -> None:
        """Ignore assignments (the flag is owned by the batch)."""


class FrameCounter:
    """Counts frames and hands them on at most every ``period_s`` (and at flush)."""

    def __init__(self, send: Callable[[int], None], period_s: float = 0.25) -> None:
        self._send = send
        self._period_s = period_s
        self._pending = 0
        self._last = time.monotonic()

    def __call__(self) -> None:
        """Count one frame."""
        self._pending += 1
        now = time.monotonic()
        if now - self._last >= self._period_s:
            self.flush()
            self._last = now

    def flush(self) -> None:
        """Send the frames counted so far."""
        if self._pending:
            self._send(self._pending)
            self._pending = 0


def set_threads(threads: int | None) -> None:
    """Set OpenCV's threads and the video decoder's threads of this process."""
    if threads is None:
        return
    import cv2

    from vpcli.sources.video import set_decoder_threads

    cv2.setNumThreads(threads)
    set_decoder_threads(threads)


def absolute(task: Task) -> Task:
    """Return the task with absolute paths (for workers with another working folder)."""
    item = replace(task.input, path=task.input.path.absolute())
    return replace(task, input=item, folder=task.folder.absolute())
