"""The ``with`` protocol of the objects that hold a file, a port or a thread.

Two shapes, written once: what is opened by its constructor closes on
leaving the block (:class:`Closing`); what runs a thread starts on entering
it and stops on leaving (:class:`Running`). Either way the block ends the
resource whatever ends the block, and an exception passes through.
"""

from __future__ import annotations

from types import TracebackType
from typing import Self

__all__ = ["Closing", "Running"]


class Closing:
    """``with obj:`` ends in ``obj.close()``."""

    __slots__ = ()

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Running:
    """``with obj:`` calls ``obj.start()`` on the way in and ``obj.stop()`` on the way out."""

    __slots__ = ()

    def start(self) -> object:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
