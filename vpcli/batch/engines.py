"""Where the runs of a batch execute: this process, a pool of processes, or a Dask cluster."""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import signal
import time
from collections import Counter, deque
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from typing import Any, Protocol
from uuid import uuid4

from vpcli.batch.plan import RunSettings, Task
from vpcli.batch.worker import (
    FAILED,
    INTERRUPTED,
    NOT_RUN,
    FrameCounter,
    RunResult,
    SharedStop,
    absolute,
    run_task,
    set_threads,
)
from vpcli.errors import UsageError
from vpcli.run import StopRequest

POLL_S = 0.2
DASK_POLL_S = 0.5
DASK_STOP_WAIT_S = 60.0
POOL_ATTEMPTS = 2
"""A run whose worker process dies is tried once more in a new pool, then recorded failed."""


class Monitor(Protocol):
    """What the engines report to: frames analysed, runs running, rows finished."""

    def frames(self, count: int) -> None:
        """Count frames analysed."""
        ...

    def running(self, count: int) -> None:
        """Set the number of runs under way."""
        ...

    def finished(self, row: RunResult) -> None:
        """Record the row of a finished (or never started) run."""
        ...


def not_run(task: Task) -> RunResult:
    """Return the row of a run that was not started."""
    return RunResult(input=task.input.label, run=task.run, status=NOT_RUN)


def _signum(name: str | None) -> int:
    """Return the number of a signal name (0 for none)."""
    return int(signal.Signals[name]) if name else 0


def run_serial(
    tasks: Sequence[Task],
    settings: RunSettings,
    *,
    command: str,
    monitor: Monitor,
    stop: StopRequest,
    threads: int | None,
) -> None:
    """Run the tasks one after another in this process."""
    set_threads(threads)
    for task in tasks:
        if stop.signal_name is not None:
            monitor.finished(not_run(task))
            continue
        monitor.running(1)
        row = run_task(
            task, settings, command=command, stop=stop, on_frame=lambda: monitor.frames(1)
        )
        monitor.running(0)
        monitor.finished(row)


_pool_state: dict[str, Any] = {}


def _init_pool_worker(flag: Any, frames: Any, threads: int | None, parent_pid: int) -> None:
    """Set up a pool process: Ctrl-C is the batch's to handle, threads, the shared stop flag."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _pool_state["stop"] = SharedStop(lambda: int(flag.value), parent_pid)
    _pool_state["frames"] = frames
    set_threads(threads)


def _pool_run(task: Task, settings: RunSettings, command: str) -> RunResult:
    """Run one task in a pool process, sending frame counts to the batch."""
    frames = _pool_state["frames"]
    counter = FrameCounter(frames.put)
    try:
        return run_task(task, settings, command=command, stop=_pool_state["stop"], on_frame=counter)
    finally:
        counter.flush()


def _drain(frames: Any, monitor: Monitor) -> None:
    """Hand the frame counts the workers sent to the monitor."""
    while True:
        try:
            monitor.frames(int(frames.get_nowait()))
        except queue_module.Empty:
            return


def run_pool(
    tasks: Sequence[Task],
    settings: RunSettings,
    *,
    command: str,
    monitor: Monitor,
    stop: StopRequest,
    jobs: int,
    threads: int | None,
) -> None:
    """Run the tasks in ``jobs`` processes, at most ``jobs`` at once; retry lost workers once."""
    context = multiprocessing.get_context("spawn")
    flag = context.Value("i", 0)
    frames = context.Queue()
    pending = deque(tasks)
    attempts: Counter[str] = Counter()
    while pending:
        pool = ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=context,
            initializer=_init_pool_worker,
            initargs=(flag, frames, threads, os.getpid()),
        )
        running: dict[Future[RunResult], Task] = {}
        try:
            _pool_round(
                pool,
                pending,
                running,
                attempts,
                flag,
                frames,
                monitor,
                stop,
                jobs,
                command,
                settings,
            )
        except KeyboardInterrupt:  # a second Ctrl-C: stop the workers now
            for process in list(getattr(pool, "_processes", {}).values()):
                process.kill()
            for task in running.values():
                monitor.finished(_interrupted(task, "SIGINT"))
            for task in pending:
                monitor.finished(not_run(task))
            pending.clear()
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
            _drain(frames, monitor)
            monitor.running(0)


def _pool_round(
    pool: ProcessPoolExecutor,
    pending: deque[Task],
    running: dict[Future[RunResult], Task],
    attempts: Counter[str],
    flag: Any,
    frames: Any,
    monitor: Monitor,
    stop: StopRequest,
    jobs: int,
    command: str,
    settings: RunSettings,
) -> None:
    """Feed one pool until the tasks are done or it breaks (a worker process died)."""
    broken = False
    while pending or running:
        name = stop.signal_name
        if name is not None:
            flag.value = _signum(name)
            while pending:
                monitor.finished(not_run(pending.popleft()))
        while pending and len(running) < jobs and not broken:
            task = pending.popleft()
            running[pool.submit(_pool_run, task, settings, command)] = task
        monitor.running(len(running))
        if not running:
            return
        done, _ = wait(running, timeout=POLL_S, return_when=FIRST_COMPLETED)
        _drain(frames, monitor)
        for future in done:
            task = running.pop(future)
            try:
                monitor.finished(future.result())
            except BrokenProcessPool:
                broken = True
                attempts[task.run] += 1
                if attempts[task.run] >= POOL_ATTEMPTS or stop.signal_name is not None:
                    monitor.finished(_lost(task, attempts[task.run]))
                else:
                    pending.appendleft(task)
        if broken and not running:
            return


def _lost(task: Task, attempts: int) -> RunResult:
    """Return the row of a run whose worker process died."""
    return RunResult(
        input=task.input.label,
        run=task.run,
        status=FAILED,
        exit_code=1,
        error=f"its worker process died ({attempts} attempts): killed, or out of memory",
    )


def _interrupted(task: Task, name: str) -> RunResult:
    """Return the row of a run cut off by a signal."""
    code = 143 if name == "SIGTERM" else 130
    row = RunResult(input=task.input.label, run=task.run, status=INTERRUPTED)
    return replace(row, exit_code=code, error=f"interrupted by {name}")


class _DaskFlag:
    """Reads the batch's stop signal from a Dask Variable, at most every DASK_POLL_S."""

    def __init__(self, name: str) -> None:
        import distributed

        variable: Any = distributed.Variable
        self._variable: Any = variable(name)
        self._value = 0
        self._last = 0.0

    def __call__(self) -> int:
        """Return the signal number the batch received (0: none)."""
        now = time.monotonic()
        if not self._value and now - self._last >= DASK_POLL_S:
            self._last = now
            self._value = int(self._variable.get())
        return self._value


def _dask_run(
    task: Task, settings: RunSettings, command: str, flag: str, progress: str, threads: int | None
) -> RunResult:
    """Run one task on a Dask worker; frame counts go to a Dask queue about once a second."""
    import distributed

    set_threads(threads)
    queue: Any = distributed.Queue
    frames = queue(progress)
    counter = FrameCounter(frames.put, period_s=1.0)
    try:
        stop = SharedStop(_DaskFlag(flag))
        return run_task(task, settings, command=command, stop=stop, on_frame=counter)
    finally:
        counter.flush()


def connect(address: str) -> Any:
    """Return a Dask client of the scheduler at ``address``; UsageError when it cannot."""
    import distributed

    client: Any = distributed.Client
    try:
        return client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc


def run_dask(
    tasks: Sequence[Task],
    settings: RunSettings,
    *,
    command: str,
    monitor: Monitor,
    stop: StopRequest,
    address: str,
    threads: int | None,
) -> None:
    """Run the tasks on the Dask cluster at ``address``; workers read and write by path."""
    import distributed

    dask: Any = distributed

    token = uuid4().hex[:12]
    with connect(address) as client:
        flag = dask.Variable(f"vpcli-stop-{token}", client=client)
        flag.set(0)
        frames = dask.Queue(f"vpcli-frames-{token}", client=client)
        futures = {
            client.submit(
                _dask_run,
                absolute(task),
                settings,
                command,
                flag.name,
                frames.name,
                threads,
                key=f"vpcli-batch-{token}-{task.run}",
                pure=False,
            ): task
            for task in tasks
        }
        finished = dask.as_completed(list(futures), loop=client.loop)
        left = dict(futures)
        stop_deadline: float | None = None
        while left:
            batch = finished.next_batch(block=False) if not finished.is_empty() else []
            for future in batch:
                if future in left:  # cancelled ones were recorded already
                    monitor.finished(_dask_row(future, left.pop(future)))
            _drain_dask(frames, monitor)
            monitor.running(_processing(client, left))
            name = stop.signal_name
            if name is not None and stop_deadline is None:
                flag.set(_signum(name))
                stop_deadline = time.monotonic() + DASK_STOP_WAIT_S
                _cancel_queued(client, left, monitor)
            if stop_deadline is not None and time.monotonic() > stop_deadline:
                client.cancel(list(left))
                for task in left.values():
                    monitor.finished(_interrupted(task, name or "SIGINT"))
                left.clear()
            if not batch:
                time.sleep(POLL_S)
        _drain_dask(frames, monitor)
        monitor.running(0)
        flag.delete()


def _dask_row(future: Any, task: Task) -> RunResult:
    """Return the row of a finished Dask future (its infrastructure errors as failures)."""
    from distributed import KilledWorker

    if future.cancelled():
        return not_run(task)
    try:
        return future.result()  # type: ignore[no-any-return]
    except KilledWorker as exc:
        message = f"its Dask worker was lost on every attempt ({exc})"
    except Exception as exc:
        message = f"Dask: {type(exc).__name__}: {exc}"
    return RunResult(
        input=task.input.label, run=task.run, status=FAILED, exit_code=1, error=message
    )


def _processing(client: Any, left: dict[Any, Task]) -> int:
    """Return how many of the runs left are on a worker now."""
    try:
        keys = {k for ks in client.processing().values() for k in ks}
    except Exception:
        return 0
    return sum(1 for f in left if f.key in keys)


def _cancel_queued(client: Any, left: dict[Any, Task], monitor: Monitor) -> None:
    """Cancel the runs not yet on a worker (after a signal); record them as not run."""
    try:
        keys = {k for ks in client.processing().values() for k in ks}
    except Exception:
        return
    queued = [f for f in left if f.key not in keys and not f.done()]
    client.cancel(queued)
    for future in queued:
        monitor.finished(not_run(left.pop(future)))


def _drain_dask(frames: Any, monitor: Monitor) -> None:
    """Hand the frame counts on the Dask queue to the monitor."""
    try:
        size = frames.qsize()
        if size:
            for count in frames.get(batch=size):
                monitor.frames(int(count))
    except Exception:
        return
