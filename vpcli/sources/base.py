"""The frame-source protocol: every input yields gray frames with their timestamps."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from vpcli.errors import DecodeError, UsageError
from vpcli.limits import DEFAULT_LIMITS, LimitsParams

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


class FrameSource(AbstractContextManager["FrameSource"], Protocol):
    """An input: a context manager (``with`` opens and closes it) iterating frames in time order.

    The sources close through :class:`vpcli.closing.ClosedOnExit`.
    """

    name: str
    stats: SourceStats

    def __iter__(self) -> Iterator[Frame]:
        """Yield the frames in time order."""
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
