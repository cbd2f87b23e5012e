"""The frame-source protocol: every input yields gray frames with their timestamps."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol

import numpy as np
import numpy.typing as npt

MAX_FRAME_PIXELS = 64_000_000
"""Frames larger than this (say 8000 x 8000) are rejected before memory is allocated."""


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


class FrameSource(Protocol):
    """An input: a context manager that iterates frames in time order."""

    name: str
    stats: SourceStats

    def __enter__(self) -> FrameSource:
        """Open the input."""
        ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the input."""
        ...

    def __iter__(self) -> Iterator[Frame]:
        """Yield the frames in time order."""
        ...

    def estimated_frames(self) -> int | None:
        """Return the number of frames the input holds, when known without decoding."""
        ...


def check_frame_size(width: int, height: int, where: str) -> None:
    """Raise DecodeError for a frame of absurd or empty declared size."""
    from vpcli.errors import DecodeError

    if width <= 0 or height <= 0 or width * height > MAX_FRAME_PIXELS:
        raise DecodeError(f"{where}: frame size {width}x{height} is not plausible")
