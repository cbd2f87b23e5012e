"""The frame-source protocol: every input yields gray frames with their timestamps."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from vpcli.errors import DecodeError, UsageError
from vpcli.limits import DEFAULT_LIMITS, LimitsParams

if TYPE_CHECKING:
    from vpcli.sources import FrameSelection

MAX_FRAME_PIXELS = DEFAULT_LIMITS.max_frame_pixels
"""The default pixel budget of a frame (``limits.max_frame_pixels``, 8000 x 8000)."""

MIN_FPS, MAX_FPS = 1e-3, 1e6
"""The range of --fps (image folders), frames per second."""

MAX_TIMESTAMP_NS = 2**63 - 1
"""Frame times must lie in 0 .. 2^63 - 1 ns: what every output (MCAP, Rerun) can hold."""

MAX_REASONS = 5
"""How many distinct reasons for undecodable frames a source keeps as warnings."""


@dataclass(frozen=True)
class Frame:
    """One decoded input frame.

    ``index`` counts the frames of the input from 0 (before any selection);
    ``timestamp_ns`` is on the input's own time base; ``image`` is gray uint8 (H, W).
    """

    index: int
    timestamp_ns: int
    image: npt.NDArray[np.uint8]


@dataclass
class SourceStats:
    """What a source skipped or noticed while reading, for the run summary."""

    undecodable: int = 0
    out_of_order: int = 0
    duplicates: int = 0
    warnings: list[str] = field(default_factory=list)
    reasons: set[str] = field(default_factory=set)

    def skipped(self, where: str, reason: str) -> None:
        """Count an undecodable frame; keep its reason as a warning (the first few kinds)."""
        self.undecodable += 1
        if reason not in self.reasons and len(self.reasons) < MAX_REASONS:
            self.reasons.add(reason)
            self.warnings.append(f"skipped undecodable frame ({where}): {reason}")


class Pick(Enum):
    """What a source does with a frame, decided from its time before it is decoded."""

    DECODE = "decode"
    """Decode it, then ask :meth:`FramePicker.decoded` whether to yield it."""
    SKIP = "skip"
    """Drop it without decoding: the selection does not keep it."""
    STOP = "stop"
    """Stop reading: the selection is complete."""


class FramePicker:
    """Applies a frame selection inside a source, so that dropped frames are not decoded.

    Times are measured from the input's first decoded frame. The stride of ``every``
    counts the frames in the time window; a frame it drops is taken as decodable
    (it is not decoded to find out), a frame it keeps that cannot be decoded is skipped
    and the next one is kept in its place. ``offered``, ``first_ns`` and ``last_ns``
    describe every frame the source offered, for the message of an empty selection.
    """

    def __init__(self, selection: FrameSelection | None = None) -> None:
        self.start_ns = 0 if selection is None else round(selection.start_s * 1e9)
        end_s = None if selection is None else selection.end_s
        self.end_ns = None if end_s is None else round(end_s * 1e9)
        self.every = 1 if selection is None else selection.every
        self.max_frames = None if selection is None else selection.max_frames
        self.offered = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self._in_window = 0
        self._kept = 0
        self._done = False

    def decide(self, timestamp_ns: int) -> Pick:
        """Return whether to decode the frame at this time, drop it, or stop."""
        if self._done:
            return Pick.STOP
        if self.first_ns is None:
            return Pick.DECODE  # the first decoded frame sets the origin of the times
        rel = timestamp_ns - self.first_ns
        if self.end_ns is not None and rel > self.end_ns:
            self._done = True
            return Pick.STOP
        if rel < self.start_ns:
            self._offer(timestamp_ns)
            return Pick.SKIP
        if self._in_window % self.every:
            self._in_window += 1
            self._offer(timestamp_ns)
            return Pick.SKIP
        return Pick.DECODE

    def decoded(self, timestamp_ns: int) -> bool:
        """Count a frame decoded after :meth:`decide`; return True to yield it."""
        if self.first_ns is None:
            self.first_ns = timestamp_ns
        self._offer(timestamp_ns)
        rel = timestamp_ns - self.first_ns
        if rel < self.start_ns:
            return False
        self._in_window += 1
        self._kept += 1
        if self.max_frames is not None and self._kept >= self.max_frames:
            self._done = True
        return True

    def _offer(self, timestamp_ns: int) -> None:
        """Count a frame the source offered."""
        self.offered += 1
        self.last_ns = timestamp_ns


class FrameSource(AbstractContextManager["FrameSource"], Protocol):
    """An input: a context manager (``with`` opens and closes it) iterating frames in time order.

    The sources close through :class:`vpcli.closing.ClosedOnExit`.
    """

    name: str
    stats: SourceStats

    def __iter__(self) -> Iterator[Frame]:
        """Yield the frames in time order."""
        ...

    def frames(self, picker: FramePicker) -> Iterator[Frame]:
        """Yield the frames the picker keeps, in time order, not decoding the others."""
        ...

    def estimated_frames(self) -> int | None:
        """Return the number of frames the input holds, when known without decoding."""
        ...


def check_frame_size(
    width: int, height: int, where: str, limits: LimitsParams = DEFAULT_LIMITS
) -> None:
    """Raise DecodeError for a frame of empty declared size or one over the pixel budget."""
    limits.check_frame(width, height, where)


def check_fps(fps: float) -> float:
    """Return the frame rate of an image folder, or raise UsageError when out of range."""
    if not (MIN_FPS <= fps <= MAX_FPS):  # also false for NaN
        raise UsageError(f"--fps must be between {MIN_FPS:g} and {MAX_FPS:g}, got {fps}")
    return fps


def check_timestamp(timestamp_ns: int, where: str, what: str = "time") -> None:
    """Raise DecodeError for a frame time the outputs cannot hold (negative, over 2^63)."""
    if not 0 <= timestamp_ns <= MAX_TIMESTAMP_NS:
        raise DecodeError(
            f"{where}: its {what} {timestamp_ns} ns is outside 0 .. 2^63-1 ns, "
            "the range the outputs can hold"
        )
