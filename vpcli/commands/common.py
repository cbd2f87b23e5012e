"""What every command shares: errors as one line and an exit code, logging on stderr."""

from __future__ import annotations

import functools
import logging
import os
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import Annotated, Any, ParamSpec, TextIO, TypeVar

import typer

from vpcli.errors import OutputError, VpcliError

P = ParamSpec("P")
R = TypeVar("R")

EXIT_FAILED = 1
EXIT_SIGINT = 130

log = logging.getLogger("vpcli")

LOG_LEVELS = {"quiet": logging.WARNING, "verbose": logging.INFO, "debug": logging.DEBUG}
"""The level of the ``vpcli`` logger: by default, with ``-v/--verbose``, with ``--debug``."""


class StderrHandler(logging.Handler):
    """Writes each record as one line ``vpcli: <level>: <message>`` on the current stderr.

    The stream is looked up at every record, not kept: a test runner (or a user) may replace
    ``sys.stderr`` between commands. Debug lines also name the module that logged them.
    """

    def emit(self, record: logging.LogRecord) -> None:
        """Print the record on stderr."""
        try:
            where = f"[{record.name}] " if record.levelno < logging.INFO else ""
            print(
                f"vpcli: {record.levelname.lower()}: {where}{record.getMessage()}", file=sys.stderr
            )
        except Exception:
            self.handleError(record)


STDERR_HANDLER = StderrHandler()
"""The one handler the command line installs on the ``vpcli`` logger (library code has none)."""


def configure_logging(*, verbose: bool, debug: bool) -> None:
    """Set the ``vpcli`` logger's level (warning, info with verbose, debug) and its handler."""
    logger = logging.getLogger("vpcli")
    logger.setLevel(LOG_LEVELS["debug" if debug else "verbose" if verbose else "quiet"])
    logger.addHandler(STDERR_HANDLER)  # once: addHandler skips a handler already there


OUTPUTS_PANEL = "Outputs"

ForceOption = Annotated[
    bool, typer.Option("--force", help="Overwrite existing results.", rich_help_panel=OUTPUTS_PANEL)
]
RrdOption = Annotated[
    bool,
    typer.Option(
        "--rrd/--no-rrd", help="Write the Rerun recording.", rich_help_panel=OUTPUTS_PANEL
    ),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar and no summary.")]


def debug_enabled() -> bool:
    """Return True when tracebacks should be shown (``--debug`` or ``VPCLI_DEBUG=1``)."""
    return os.environ.get("VPCLI_DEBUG", "") not in ("", "0")


def fail(message: str, code: int = EXIT_FAILED) -> typer.Exit:
    """Print one error line on stderr and return the Exit to raise."""
    print(f"vpcli: error: {message}", file=sys.stderr)
    return typer.Exit(code)


class GuardedStdout:
    """Standard output whose failures are OutputErrors: full disk, closed descriptor, EIO.

    A closed pipe (``vpcli export RUN | head``) still raises BrokenPipeError, which click
    turns into a quiet exit.
    """

    def __init__(self, stream: TextIO | None) -> None:
        self.stream = stream

    def _target(self) -> TextIO:
        """Return the real stream, or raise when standard output is closed."""
        if self.stream is None:
            raise OutputError("cannot write to standard output: it is closed")
        return self.stream

    def write(self, text: str) -> int:
        """Write text; raise OutputError when standard output fails."""
        try:
            return self._target().write(text)
        except BrokenPipeError:
            raise
        except (OSError, ValueError) as exc:  # ValueError: I/O on a closed file
            raise OutputError(f"cannot write to standard output: {_reason(exc)}") from exc

    def flush(self) -> None:
        """Flush; raise OutputError when standard output fails."""
        if self.stream is None:
            return
        try:
            self.stream.flush()
        except BrokenPipeError:
            raise
        except (OSError, ValueError) as exc:
            raise OutputError(f"cannot write to standard output: {_reason(exc)}") from exc

    def __getattr__(self, name: str) -> Any:
        """Everything else (encoding, isatty, fileno, ...) from the real stream."""
        if self.stream is None:
            return {"encoding": "utf-8", "errors": "strict"}.get(name) or _closed_attribute(name)
        return getattr(self.stream, name)


def _closed_attribute(name: str) -> Any:
    """Attributes of a closed standard output: isatty is False, the rest is missing."""
    if name == "isatty":
        return lambda: False
    raise AttributeError(name)


def _reason(exc: Exception) -> str:
    """The OS reason of an I/O error, without its errno."""
    return str(getattr(exc, "strerror", None) or exc)


def command_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Wrap a command: vpcli errors become one line on stderr and their exit code.

    Standard output is guarded for the command's run (see :class:`GuardedStdout`), and
    flushed before the command returns, so a failed write is an error, not a message at
    interpreter exit. An exception that is not a vpcli error is a bug: without
    ``--debug`` it is reported in one line too.
    """

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        real = sys.stdout
        guarded = real if isinstance(real, GuardedStdout) else GuardedStdout(real)
        sys.stdout = guarded  # type: ignore[assignment]
        try:
            result = func(*args, **kwargs)
            guarded.flush()
            return result
        except VpcliError as exc:
            if debug_enabled():
                raise
            raise fail(str(exc), exc.exit_code) from None
        except KeyboardInterrupt:
            if debug_enabled():
                raise
            raise fail("interrupted", EXIT_SIGINT) from None
        except (typer.Exit, typer.Abort, BrokenPipeError):
            raise
        except MemoryError:
            if debug_enabled():
                raise
            raise fail("out of memory; lower the budgets of [limits] in the config") from None
        except Exception as exc:
            if debug_enabled():
                raise
            raise fail(
                f"internal error: {type(exc).__name__}: {exc} (a bug in vpcli; "
                "rerun with --debug for the traceback and report it)"
            ) from None
        finally:
            sys.stdout = real

    return wrapper


def recorded_command(argv: Sequence[str]) -> str:
    """Return the command line a run records: ``vpcli`` and the arguments after the program.

    ``argv`` is ``sys.argv``: ``[program, --debug, analyze, X]`` is recorded as
    ``vpcli --debug analyze X`` (quoted for a shell where needed); no arguments: "".
    """
    return shlex.join(["vpcli", *argv[1:]]) if len(argv) > 1 else ""
