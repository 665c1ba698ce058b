"""The command line's stop signals, shared by the run and the hub.

SIGINT, SIGTERM and SIGHUP (a closed terminal, a supervisor's "stop") each
end a long-running command cleanly: what it holds is written and its last
line printed, where their defaults would kill it first.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

__all__ = ["StopSignal", "stop_signals"]


class StopSignal:
    """Whether SIGINT, SIGTERM or SIGHUP asked the command to stop; the main loop polls it.

    A plain attribute, not a ``threading.Event``: a handler runs in the main
    thread between two of its bytecodes, possibly inside ``Event.wait`` while
    that thread holds the Event's lock, and ``Event.set`` would then wait for
    that lock forever. Assigning an attribute takes no lock.
    """

    __slots__ = ("signum",)

    def __init__(self) -> None:
        self.signum: int | None = None

    @property
    def requested(self) -> bool:
        return self.signum is not None


@contextlib.contextmanager
def stop_signals() -> Iterator[StopSignal]:
    """Catch the three stop signals for the block; the old handlers come back after it."""
    stop = StopSignal()

    def handler(signum: int, frame: object) -> None:
        stop.signum = signum

    signals = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)
