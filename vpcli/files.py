"""Writing files under a temporary name (``.part``) and moving them into place once complete."""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

PART_SUFFIX = ".part"


def part_path(path: Path) -> Path:
    """Return the temporary name a file carries while it is being written."""
    return path.with_name(path.name + PART_SUFFIX)


def publish(path: Path) -> None:
    """Move a finished temporary file to its final name (atomic on one file system)."""
    part_path(path).replace(path)


class ClosedOnExit:
    """Base of the output writers: leaving the ``with`` block calls ``close()``, always.

    So a file is finalised also when the run stops on an error or an interrupt.
    """

    def close(self) -> None:
        """Finalise the output (each writer defines it)."""
        raise NotImplementedError

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close on any exit."""
        self.close()
