"""Frame sources: video files, image folders and globs, MCAP logs; one lookup picks one."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from vpcli.config import FrameSelection
from vpcli.errors import InputError, UsageError
from vpcli.limits import DEFAULT_LIMITS, LimitsParams
from vpcli.sources.base import Frame, FramePicker, FrameSource, Pick, SourceStats, check_fps
from vpcli.sources.images import IMAGE_SUFFIXES, is_glob

TimeBase = Literal["log", "header"]

MCAP_SUFFIXES = (".mcap",)


@dataclass(frozen=True)
class SourceOptions:
    """How to read an input: frame rate for image folders, topic and time base for logs."""

    fps: float = 30.0
    topic: str | None = None
    time_base: TimeBase = "log"
    strict: bool = False
    stream: int | None = None
    rotation: bool = True
    timestamps: Path | None = None
    """A table of capture times for an image folder (see vpcli.sources.timestamps)."""
    limits: LimitsParams = DEFAULT_LIMITS


MCAP_MAGIC = b"\x89MCAP0\r\n"


def _has_mcap_magic(path: Path) -> bool:
    """True when a file starts with the MCAP magic bytes."""
    try:
        with path.open("rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def rosbag2_parts(path: Path) -> list[Path] | None:
    """Return the MCAP parts of a rosbag2 folder (metadata.yaml beside .mcap files), or None."""
    if not path.is_dir() or not (path / "metadata.yaml").is_file():
        return None
    from vpcli.sources.images import natural_key

    parts = [p for p in path.iterdir() if p.suffix.lower() in MCAP_SUFFIXES and p.is_file()]
    return sorted(parts, key=natural_key) or None


def source_kind(path: Path) -> str:
    """Return 'images', 'mcap', 'rosbag2' or 'video' for an input path (a glob is images).

    An MCAP file is recognised by its extension or, under any other name, by its magic.
    """
    if is_glob(path):
        return "images"
    if path.is_dir():
        return "rosbag2" if rosbag2_parts(path) else "images"
    if path.suffix.lower() in MCAP_SUFFIXES:
        return "mcap"
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return "images"
    if path.is_file() and _has_mcap_magic(path):
        return "mcap"
    return "video"


def open_source(paths: Sequence[Path], options: SourceOptions) -> FrameSource:
    """Return the frame source for one or more input paths."""
    if not paths:
        raise UsageError("no input given")
    kinds = {source_kind(p) for p in paths}
    for p in paths:
        if source_kind(p) != "images" and not p.exists():
            raise InputError(f"input not found: {p}")
    if kinds == {"mcap"}:
        if options.timestamps is not None:
            raise UsageError(
                "--timestamps gives the times of an image folder; MCAP logs carry their own"
            )
        from vpcli.sources.mcap_log import McapSource

        return McapSource(list(paths), options)
    if kinds == {"rosbag2"} and len(paths) == 1:
        from vpcli.sources.mcap_log import McapSource

        bag = McapSource(rosbag2_parts(paths[0]) or [], options)
        bag.name = paths[0].name or bag.name
        return bag
    if len(paths) > 1:
        if kinds == {"images"} and all(p.is_file() for p in paths):
            from vpcli.sources.images import ImageFolderSource

            # the shell expanded an unquoted glob (frames/*.png): the files are the frames
            return ImageFolderSource(
                list(paths),
                fps=options.fps,
                strict=options.strict,
                limits=options.limits,
                timestamps=options.timestamps,
            )
        raise UsageError(
            "several inputs can only be the files of one split MCAP log or image files; "
            "analyse videos and image folders one at a time (quote a glob: 'frames/*.png')"
        )
    path = paths[0]
    if kinds == {"images"}:
        from vpcli.sources.images import ImageFolderSource

        return ImageFolderSource(
            path,
            fps=options.fps,
            strict=options.strict,
            timestamps=options.timestamps,
            limits=options.limits,
        )
    if options.timestamps is not None:
        raise UsageError("--timestamps gives the times of an image folder; a video has its own")
    from vpcli.sources.video import VideoSource

    return VideoSource(
        path,
        strict=options.strict,
        limits=options.limits,
        stream=options.stream,
        rotation=options.rotation,
    )


__all__ = [
    "Frame",
    "FramePicker",
    "FrameSelection",
    "FrameSource",
    "Pick",
    "SourceOptions",
    "SourceStats",
    "check_fps",
    "is_glob",
    "open_source",
    "rosbag2_parts",
    "source_kind",
]
