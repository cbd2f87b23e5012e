"""Writing files under a temporary name (``.part``) and moving them into place once complete."""

from __future__ import annotations

from pathlib import Path

PART_SUFFIX = ".part"


def part_path(path: Path) -> Path:
    """Return the temporary name a file carries while it is being written."""
    return path.with_name(path.name + PART_SUFFIX)


def publish(path: Path) -> None:
    """Move a finished temporary file to its final name (atomic on one file system)."""
    part_path(path).replace(path)
