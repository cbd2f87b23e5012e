"""Wiring a frame source through the core pipeline into the sinks, with a run summary."""

from __future__ import annotations

import logging
import math
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from types import FrameType
from typing import Any, Protocol

from vpcli.core.diagnosis import diagnose
from vpcli.core.pipeline import Pipeline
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
    with ExitStack() as stack:
        for sink in sinks:
            stack.enter_context(sink)
        try:
            for frame in frames:
                summary.frames_read += 1
                if summary.first_timestamp_ns is None:
                    summary.first_timestamp_ns = frame.timestamp_ns
                if last_shape is not None and frame.image.shape != last_shape:
                    summary.restarts += 1
                    log.info("frame %d: the frame size changed; the pipeline restarts", frame.index)
                last_shape = frame.image.shape
                result = pipeline.step(
                    frame.image, frame_index=frame.index, timestamp_ns=frame.timestamp_ns
                )
                summary.last_timestamp_ns = frame.timestamp_ns
                if result is not None:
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
                    for sink in sinks:
                        sink.write(result)
                    summary.frames_analysed += 1
                    summary.frames_no_plane += result.status is Status.NO_PLANE
                    summary.frames_no_motion += result.status is Status.NO_MOTION
                    reasons[result.reason] += 1
                    sum_t += result.command.translation_m
                    sum_r += result.command.rotation_rad
                if on_frame is not None:
                    on_frame(frame)
                if stop is not None and stop.signal_name is not None:
                    error = stop.error()
                    break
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
