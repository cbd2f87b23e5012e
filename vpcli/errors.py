"""The one error tree of vpcli; the CLI turns each into one line and an exit code.

VpcliError                 root: every error vpcli raises on purpose
 +-- UsageError            bad option or config value (exit 2)
 +-- InputError            input missing, unreadable or of an unknown kind (exit 1)
 |    +-- DecodeError      one frame or message could not be decoded (skipped unless --strict)
 +-- OutputError           results cannot be written: exist already, unwritable, disk full (exit 1)
 +-- Interrupted           the run was stopped by SIGINT or SIGTERM (exit 130 / 143)
"""

from __future__ import annotations


class VpcliError(Exception):
    """Root of every error vpcli raises on purpose."""

    exit_code = 1


class UsageError(VpcliError):
    """A bad option, parameter value or config file."""

    exit_code = 2


class InputError(VpcliError):
    """The input is missing, unreadable or not of a kind vpcli reads."""


class DecodeError(InputError):
    """One frame or message could not be decoded."""


class OutputError(VpcliError):
    """Results cannot be written."""

    @classmethod
    def cannot_write(cls, path: object, exc: OSError) -> OutputError:
        """Return the error for an OS failure writing ``path`` (its reason, not errno)."""
        return cls(f"cannot write {path}: {exc.strerror or exc}")


class Interrupted(VpcliError):
    """The run was stopped by a signal; outputs were finalised."""

    def __init__(self, signal_name: str = "SIGINT", exit_code: int = 130) -> None:
        super().__init__(f"interrupted by {signal_name}")
        self.signal_name = signal_name
        self.exit_code = exit_code
