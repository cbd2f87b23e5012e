"""ClosedOnExit: the context-manager base of every frame source and output writer."""

from __future__ import annotations

from types import TracebackType


class ClosedOnExit:
    """Leaving the ``with`` block calls ``close()``, always: on success, error or interrupt.

    So an output is finalised and an input released also when a run stops early. Each
    subclass defines ``__enter__`` (open) and ``close`` (idempotent).
    """

    def close(self) -> None:
        """Finalise the output or release the input (each subclass defines it)."""
        raise NotImplementedError

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close on any exit."""
        self.close()
