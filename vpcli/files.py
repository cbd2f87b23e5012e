"""Writing files under a temporary name (``.part``) and moving them into place once complete."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable
from pathlib import Path

from vpcli.closing import ClosedOnExit

PART_SUFFIX = ".part"


def part_path(path: Path) -> Path:
    """Return the temporary name a file carries while it is being written."""
    return path.with_name(path.name + PART_SUFFIX)


def publish(path: Path) -> None:
    """Move a finished temporary file to its final name (atomic on one file system)."""
    part_path(path).replace(path)


class PartFileWriter(ClosedOnExit):
    """An output written as ``<path>.part``: ``close()`` completes it and gives it its name.

    A subclass defines :meth:`_complete` (finish and close the file; False when it is not
    open: never opened, or closed already), so ``close()`` is idempotent.
    """

    path: Path

    def _complete(self) -> bool:
        """Finish and close the file under its temporary name; False when it is not open."""
        raise NotImplementedError

    def close(self) -> None:
        """Complete the file and move it to its final name; idempotent."""
        from vpcli.errors import OutputError

        try:
            if self._complete():
                publish(self.path)
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from exc


def write_text_atomic(path: Path, text: str) -> None:
    """Write a small text file under its temporary name, then move it into place."""
    from vpcli.errors import OutputError

    try:
        part_path(path).write_text(text, encoding="utf-8")
        publish(path)
    except OSError as exc:
        raise OutputError.cannot_write(path, exc) from exc


LOCK_NAME = ".vpcli.lock"
"""The lock file a run holds in its output folder while it writes there."""


class FolderLock(ClosedOnExit):
    """An exclusive lock on an output folder, held by one run while it writes there.

    The lock is an ``fcntl``/``msvcrt`` lock on ``<folder>/.vpcli.lock`` (released by the
    operating system when the process dies, so a killed run leaves no stale lock). A
    second run into the folder fails at once with :class:`~vpcli.errors.OutputError`.
    """

    def __init__(self, folder: Path, *, remove_if_empty: bool = False) -> None:
        self.folder = folder
        self.path = folder / LOCK_NAME
        self.remove_if_empty = remove_if_empty
        self._fd: int | None = None

    def __enter__(self) -> FolderLock:
        """Take the lock, or raise OutputError when another run holds it."""
        from vpcli.errors import OutputError

        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot write to {self.folder}: {exc.strerror or exc}") from None
            if not _try_lock(fd):
                holder = _read_pid(fd)
                os.close(fd)
                by = f" (process {holder})" if holder else ""
                raise OutputError(
                    f"{self.folder} is in use by another vpcli run{by}; wait for it to "
                    "finish or choose another --out"
                )
            try:  # the holder before us may have removed the file after we opened it
                same = os.path.samestat(os.fstat(fd), self.path.stat())
            except OSError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def close(self) -> None:
        """Remove the lock file and release the lock (and the folder, if asked and empty)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(fd)
        if self.remove_if_empty:
            with contextlib.suppress(OSError):  # not empty, or already gone: keep it
                self.folder.rmdir()


def _try_lock(fd: int) -> bool:
    """Take an exclusive lock on an open file without waiting; False when it is held."""
    if sys.platform == "win32":  # pragma: no cover - Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _read_pid(fd: int) -> str:
    """Return the process id the holder wrote into the lock file, or ''."""
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except (OSError, AttributeError):
        return ""
    return text if text.isdigit() else ""


def same_file(a: Path, b: Path) -> bool:
    """True when two paths name one file (also through links), or would once written."""
    try:
        return a.samefile(b)
    except OSError:
        return a.resolve() == b.resolve()


def inside(path: Path, folder: Path) -> bool:
    """True when ``path`` lies in ``folder`` or below it."""
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def refuse_overwriting_inputs(
    outputs: Iterable[tuple[str, Path]], inputs: Iterable[Path], folders: Iterable[Path] = ()
) -> None:
    """Raise UsageError when an output (option name, path) is a file the command reads.

    ``inputs`` are files read; ``folders`` are folders whose files are read (nothing may be
    written into them). ``--force`` does not change this. Two outputs may not be one file.
    """
    from vpcli.errors import UsageError

    ins = list(inputs)
    dirs = list(folders)
    seen: list[tuple[str, Path]] = []
    for option, out in outputs:
        for path in ins:
            if same_file(out, path):
                raise UsageError(
                    f"{option} {out} is an input of this command ({path}); it is never "
                    "overwritten, also not with --force: choose another file"
                )
        for folder in dirs:
            if inside(out, folder):
                raise UsageError(
                    f"{option} {out} lies in the input folder {folder}; choose a file outside it"
                )
        for other, earlier in seen:
            if same_file(out, earlier):
                raise UsageError(f"{option} and {other} name one file ({out}); choose two")
        seen.append((option, out))
