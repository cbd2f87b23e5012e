"""Wiring a frame source through the core pipeline into the sinks, with a run summary."""

from __future__ import annotations

import logging
import math
import queue
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from types import FrameType
from typing import Any, Protocol

from vpcli.core.diagnosis import diagnose
from vpcli.core.pipeline import MeasuredPair, PairStart, Pipeline
from vpcli.core.records import FrameResult, Reason, Status
from vpcli.errors import Interrupted, VpcliError
from vpcli.sources.base import Frame, SourceStats

log = logging.getLogger(__name__)


class Sink(AbstractContextManager[Any], Protocol):
    """An output: a context manager with ``write(result)``, finalised on every exit."""

    def write(self, result: FrameResult) -> None:
        """Write one analysed frame."""
        ...


@dataclass
class RunSummary:
    """What a run did: counts, speed, and where and why it stopped early (if it did)."""

    frames_read: int = 0
    frames_analysed: int = 0
    frames_no_plane: int = 0
    frames_no_motion: int = 0
    frames_undecodable: int = 0
    stamps_out_of_order: int = 0
    stamps_duplicate: int = 0
    restarts: int = 0
    mean_translation_m: float = 0.0
    mean_rotation_rad: float = 0.0
    first_timestamp_ns: int | None = None
    last_timestamp_ns: int | None = None
    elapsed_s: float = 0.0
    frames_per_s: float = 0.0
    stopped_early: bool = False
    stop_reason: str = ""
    warnings: list[str] = field(default_factory=list)
    intrinsics: dict[str, Any] = field(default_factory=lambda: {"source": "none"})

    def to_dict(self) -> dict[str, Any]:
        """Return the summary as JSON-ready data."""
        return asdict(self)


STOP_EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143, "SIGHUP": 129}
"""The exit code of a run stopped by each signal (128 + the signal number)."""


class StopRequest:
    """Set by SIGINT, SIGTERM or SIGHUP; the run loop stops cleanly at the next frame boundary.

    Raising from a signal handler is not safe here: libraries in the loop (rerun's
    logging) catch exceptions raised inside them. A second SIGINT raises at once.
    """

    def __init__(self) -> None:
        self.signal_name: str | None = None

    def requested(self) -> bool:
        """True once a stop signal arrived."""
        return self.signal_name is not None

    def error(self) -> Interrupted | None:
        """Return the Interrupted error for the signal received, if any."""
        if self.signal_name is None:
            return None
        return Interrupted(self.signal_name, STOP_EXIT_CODES.get(self.signal_name, 130))


def _stop_signals() -> list[signal.Signals]:
    """The signals a run catches: SIGINT and SIGTERM always, SIGHUP unless ignored.

    SIGINT is caught even when the shell started vpcli with it ignored (a background job
    of a script), so that it can always be stopped with SIGINT; SIGHUP (the terminal
    closed) left ignored by ``nohup`` stays ignored, so such a run goes on.
    """
    signals = [signal.SIGINT, signal.SIGTERM]
    hup = getattr(signal, "SIGHUP", None)
    if hup is not None and signal.getsignal(hup) is not signal.SIG_IGN:
        signals.append(hup)
    return signals


@contextmanager
def stop_on_signals() -> Iterator[StopRequest]:
    """Catch SIGINT, SIGTERM and SIGHUP for the duration (main thread only) into a StopRequest."""
    request = StopRequest()

    def handler(signum: int, _frame: FrameType | None) -> None:
        if request.signal_name == "SIGINT" and signum == signal.SIGINT:
            raise KeyboardInterrupt
        request.signal_name = signal.Signals(signum).name

    try:
        previous = {s: signal.signal(s, handler) for s in _stop_signals()}
    except ValueError:  # not the main thread: signals stay as they are
        yield request
        return
    try:
        yield request
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


FINISH_QUEUE_PAIRS = 2
"""Begun pairs waiting for the finishing thread at most (each holds its frames and flow)."""

CHOOSE_QUEUE_PAIRS = 1
"""Measured pairs waiting for the choosing thread at most."""

WAIT_STEP_S = 0.1
"""How often a wait for the choosing thread looks for a signal."""

_END = object()


class _Stage:
    """A thread of its own that handles queued items in order.

    After an error, or once told to discard, it only drains its queue; the error is raised
    in the caller's thread by the next :meth:`_put` or returned by :meth:`close`.
    """

    def __init__(self, size: int, name: str) -> None:
        self._queue: queue.Queue[object] = queue.Queue(size)
        self._error: BaseException | None = None
        self._discard = False
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def _work(self) -> None:
        """Handle each item until the end mark; after an error, only drain."""
        while True:
            item = self._queue.get()
            if item is _END:
                return
            if self._error is None and not self._discard:
                try:
                    self._handle(item)
                except BaseException as exc:  # raised in the caller's thread
                    self._error = exc
            self._after()

    def _handle(self, item: object) -> None:
        """Handle one item (in this thread)."""
        raise NotImplementedError

    def _after(self) -> None:
        """Called after each item, handled or drained (in this thread)."""

    def _put(self, item: object) -> None:
        """Queue an item (waits while the queue is full); raise the thread's error."""
        if self._error is not None:
            raise self._error
        self._queue.put(item)

    def close(self, *, discard: bool = False) -> BaseException | None:
        """Handle what is queued (or drop it with ``discard``), stop; return the thread's error.

        A KeyboardInterrupt while waiting drops what is still queued, waits for the item
        being handled (the sinks must not be closed under it) and is raised again.
        """
        self._discard = self._discard or discard
        interrupted = False
        while self._thread.is_alive():
            try:
                self._queue.put(_END)
                self._thread.join()
            except KeyboardInterrupt:
                self._discard, interrupted = True, True
        if interrupted:
            raise KeyboardInterrupt
        return self._error


class Finisher(_Stage):
    """Finishes begun pairs and writes them to the sinks, in order, in a thread of its own.

    The other threads measure and choose the next pairs (decode, flow, ground) while this
    one finishes the last (dominant plane, potential, command) and writes it: the outputs
    are the same as with ``Pipeline.step``, and both cores are used. An error of the thread
    is raised in the main thread by the next :meth:`put` or by :meth:`close`.
    """

    def __init__(
        self,
        pipeline: Pipeline,
        sinks: Sequence[Sink],
        written: Callable[[FrameResult], None],
    ) -> None:
        self._pipeline = pipeline
        self._sinks = sinks
        self._written = written
        super().__init__(FINISH_QUEUE_PAIRS, "vpcli-finish")

    def _handle(self, item: object) -> None:
        """Finish a pair and write it to every sink."""
        assert isinstance(item, PairStart)
        result = self._pipeline.finish(item)
        for sink in self._sinks:
            sink.write(result)
        self._written(result)

    def put(self, start: PairStart) -> None:
        """Queue a begun pair (waits while the queue is full); raise the thread's error."""
        self._put(start)


class Chooser(_Stage):
    """Chooses the ground of measured pairs, in order, in a thread of its own, and hands them
    to the finisher.

    The main thread measures the next pair (decode, flow) while this one chooses the ground
    of the last: ``Pipeline.chosen_needed`` says how far it may run ahead, so the outputs are
    the same as with ``Pipeline.step``. An error of the thread (or of the finisher it hands
    to) is raised in the main thread by the next :meth:`put`, :meth:`wait` or by
    :meth:`close`; the finisher is closed by the caller.
    """

    def __init__(self, pipeline: Pipeline, finisher: Finisher) -> None:
        self._pipeline = pipeline
        self._finisher = finisher
        self._chosen = 0
        self._changed = threading.Condition()
        self._start: PairStart | None = None
        super().__init__(CHOOSE_QUEUE_PAIRS, "vpcli-choose")

    def _handle(self, item: object) -> None:
        """Choose a pair's ground (handed on in ``_after``)."""
        assert isinstance(item, MeasuredPair)
        self._start = self._pipeline.choose(item)

    def _after(self) -> None:
        """Count the pair, chosen or drained, then hand it on: the next frame may be measured
        before this pair is queued for the finisher."""
        with self._changed:
            self._chosen += 1
            self._changed.notify_all()
        start, self._start = self._start, None
        if start is not None:
            try:
                self._finisher.put(start)
            except BaseException as exc:  # raised in the main thread
                self._error = exc

    def wait(self, count: int) -> None:
        """Wait until this many pairs are chosen; raise the thread's error."""
        with self._changed:
            while self._chosen < count and self._error is None and self._thread.is_alive():
                self._changed.wait(WAIT_STEP_S)
        if self._error is not None:
            raise self._error

    def wait_for(self, pipeline: Pipeline) -> None:
        """Wait until the pipeline's next frame can be measured (``chosen_needed``, asked
        again after each wait: a chosen pair without a ground needs the next one)."""
        needed = pipeline.chosen_needed()
        while True:
            self.wait(needed)
            again = pipeline.chosen_needed()
            if again <= needed:
                return
            needed = again

    def put(self, measured: MeasuredPair) -> None:
        """Queue a measured pair (waits while the queue is full); raise the thread's error."""
        self._put(measured)


def run_analysis(
    frames: Iterable[Frame],
    pipeline: Pipeline,
    sinks: Sequence[Sink],
    *,
    stats: SourceStats | None = None,
    on_frame: Callable[[Frame], None] | None = None,
    stop: StopRequest | None = None,
) -> tuple[RunSummary, BaseException | None]:
    """Run the pipeline over the frames into the sinks; return the summary and any stop error.

    The sinks are finalised before this returns, also when the source fails or the run is
    interrupted; the caller decides what the error means for the exit code.
    """
    summary = RunSummary()
    started = time.perf_counter()
    error: BaseException | None = None
    sum_t = 0.0
    sum_r = 0.0
    last_shape: tuple[int, ...] | None = None
    reasons: Counter[Reason] = Counter()

    def written(result: FrameResult) -> None:
        """Count a written result (in the finishing thread)."""
        nonlocal sum_t, sum_r
        if log.isEnabledFor(logging.DEBUG):
            log.debug(
                "frame %d at %d ns: %s%s, plane %.3f, T %.4f m, R %.4f rad",
                result.frame_index,
                result.timestamp_ns,
                result.status.value,
                f" ({result.reason.value})" if result.reason.value else "",
                result.plane_fraction,
                result.command.translation_m,
                result.command.rotation_rad,
            )
        summary.frames_analysed += 1
        summary.frames_no_plane += result.status is Status.NO_PLANE
        summary.frames_no_motion += result.status is Status.NO_MOTION
        reasons[result.reason] += 1
        sum_t += result.command.translation_m
        sum_r += result.command.rotation_rad

    with ExitStack() as stack:
        for sink in sinks:
            stack.enter_context(sink)
        finisher = Finisher(pipeline, sinks, written)
        chooser = Chooser(pipeline, finisher)

        def close(*, discard: bool = False) -> BaseException | None:
            """Close the chooser, then the finisher; return the first error of the two."""
            try:
                chosen = chooser.close(discard=discard)
            finally:
                finished = finisher.close(discard=discard)
            return chosen if chosen is not None else finished

        try:
            try:
                for frame in frames:
                    summary.frames_read += 1
                    if summary.first_timestamp_ns is None:
                        summary.first_timestamp_ns = frame.timestamp_ns
                    if last_shape is not None and frame.image.shape != last_shape:
                        summary.restarts += 1
                        log.info(
                            "frame %d: the frame size changed; the pipeline restarts", frame.index
                        )
                    last_shape = frame.image.shape
                    chooser.wait_for(pipeline)
                    measured = pipeline.measure(
                        frame.image, frame_index=frame.index, timestamp_ns=frame.timestamp_ns
                    )
                    summary.last_timestamp_ns = frame.timestamp_ns
                    if measured is not None:
                        chooser.put(measured)
                    if on_frame is not None:
                        on_frame(frame)
                    if stop is not None and stop.signal_name is not None:
                        error = stop.error()
                        break
            except KeyboardInterrupt:  # a second SIGINT: stop at once
                close(discard=True)
                raise
            except BaseException:  # what was analysed before a source error is written
                close()
                raise
            failed = close()
            if failed is not None:
                raise failed
        except KeyboardInterrupt:
            error = Interrupted("SIGINT", 130)
        except (VpcliError, OSError) as exc:
            error = exc
        if error is not None:
            summary.stopped_early = True
            where = f" after {summary.frames_read} frames" + (
                f" (last at {summary.last_timestamp_ns / 1e9:.3f} s)"
                if summary.last_timestamp_ns is not None
                else ""
            )
            summary.stop_reason = f"{error}{where}"
    if summary.frames_analysed:
        summary.mean_translation_m = sum_t / summary.frames_analysed
        summary.mean_rotation_rad = sum_r / summary.frames_analysed
    summary.warnings.extend(diagnose(reasons, summary.frames_analysed))
    if summary.restarts and 2 * summary.restarts >= summary.frames_read:
        summary.warnings.append(
            f"the frame size changed {summary.restarts} times in {summary.frames_read} "
            "frames; a pair needs two consecutive frames of one size, so only "
            f"{summary.frames_analysed} frames could be analysed"
        )
    if pipeline.too_small:
        summary.warnings.append(
            f"{pipeline.too_small} frames too small to analyse (under 16 pixels a side "
            "after --roi and --scale)"
        )
    if stats is not None:
        summary.frames_undecodable = stats.undecodable
        summary.stamps_out_of_order = stats.out_of_order
        summary.stamps_duplicate = stats.duplicates
        summary.warnings.extend(stats.warnings)
    summary.elapsed_s = time.perf_counter() - started
    if summary.elapsed_s > 0 and math.isfinite(summary.elapsed_s):
        summary.frames_per_s = summary.frames_read / summary.elapsed_s
    log.info(
        "read %d frames, analysed %d (%d without plane, %d without motion) in %.2f s",
        summary.frames_read,
        summary.frames_analysed,
        summary.frames_no_plane,
        summary.frames_no_motion,
        summary.elapsed_s,
    )
    if summary.stopped_early:
        log.info("stopped early: %s", summary.stop_reason)
    return summary, error
