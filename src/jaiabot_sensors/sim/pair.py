"""An engine and a simulated board, wired together in memory (like h11's ConnectionPair).

Both are sans-I/O, so a whole session — discovery, streaming, resets, unplugs —
runs in simulated time, deterministically and much faster than real time::

    pair = LinkPair(Engine(), SimulatedBoard(SimConfig(profile="p3")))
    pair.connect()
    pair.run_until(lambda p: p.engine.host_state is HostState.STREAMING, timeout=30)

Time advances from one deadline of either side to the next (never by more
than ``max_step``), bytes written by one side reach the other at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import CommandSent, Event
from jaiabot_sensors.sim.board import SimulatedBoard

__all__ = ["LinkPair"]


class LinkPair:
    """Drive an :class:`Engine` against a :class:`SimulatedBoard` in simulated time.

    Args:
        engine: the host side.
        board: the board; built with ``now=start``.
        start: the simulated time both sides start at.
        max_step: the longest simulated time between two pumps.
        keep_events: keep every event in :attr:`events` (else only counts).
    """

    def __init__(
        self,
        engine: Engine,
        board: SimulatedBoard,
        *,
        start: float = 0.0,
        max_step: float = 0.05,
        keep_events: bool = True,
    ) -> None:
        self.engine = engine
        self.board = board
        self.now = start
        self.max_step = max_step
        self.keep_events = keep_events
        self.events: list[Event] = []
        self.connected = False
        self.sent_at: list[float] = []
        self.bytes_to_board = 0
        self.bytes_to_host = 0

    # ------------------------------------------------------------------ link events

    def connect(self) -> list[Event]:
        """The host opens the port."""
        self.connected = True
        return self._take(self.engine.connection_made(self.now))

    def disconnect(self) -> list[Event]:
        """The host loses the port (bytes from the board are lost until :meth:`connect`)."""
        self.connected = False
        return self._take(self.engine.connection_lost(self.now))

    def inject(self, data: bytes) -> list[Event]:
        """Bytes on the line towards the host that the board did not send (noise)."""
        if not self.connected:
            return []
        return self._take(self.engine.receive_data(data, self.now))

    def reset_board(self) -> None:
        self.board.reset(self.now)

    def silence_board(self, duration: float) -> None:
        self.board.silence(self.now, duration)

    def pause_host(self, duration: float, *, read_size: int | None = None) -> list[Event]:
        """The host is not scheduled for ``duration`` (a SIGSTOP, a suspend).

        The board runs on; what it sends queues in the host's buffer, and the
        host reads it all when it runs again: in one go, or in reads of at
        most ``read_size`` bytes 1 ms apart (a tty hands over 4 kB at a time).
        The events of those reads.
        """
        queued = bytearray()
        end = self.now + duration
        while self.now < end:
            self.now = min(max(self.board.next_deadline(), self.now + 1e-6), end)
            queued += self.board.data_to_send(self.now)
        if not self.connected or not queued:
            return []
        self.bytes_to_host += len(queued)
        size = read_size or len(queued)
        events: list[Event] = []
        for i in range(0, len(queued), size):
            if i:
                self.now += 0.001
            piece = bytes(queued[i : i + size])
            events += self._take(self.engine.receive_data(piece, self.now))
        return events

    # ------------------------------------------------------------------ time

    def run(self, duration: float) -> list[Event]:
        """Advance simulated time by ``duration``; the events that happened."""
        start = len(self.events)
        taken: list[Event] = []
        end = self.now + duration
        while self.now < end:
            nxt = min(self._next_deadline(), self.now + self.max_step, end)
            self.now = max(nxt, self.now + 1e-6) if nxt < end else end
            taken += self._pump()
        return self.events[start:] if self.keep_events else taken

    def run_until(
        self, predicate: Callable[[LinkPair], bool], timeout: float, *, step: float = 0.05
    ) -> bool:
        """Run until ``predicate(self)`` holds (True) or ``timeout`` passes (False)."""
        end = self.now + timeout
        while self.now < end:
            if predicate(self):
                return True
            self.run(min(step, end - self.now))
        return predicate(self)

    # ------------------------------------------------------------------ internals

    def _next_deadline(self) -> float:
        candidates = [self.board.next_deadline()]
        if self.connected:
            deadline = self.engine.next_deadline()
            if deadline is not None:
                candidates.append(deadline)
        t = min(candidates)
        return t if math.isfinite(t) else math.inf

    def _pump(self) -> list[Event]:
        now = self.now
        events: list[Event] = []
        from_board = self.board.data_to_send(now)
        if self.connected:
            if from_board:
                self.bytes_to_host += len(from_board)
                events += self.engine.receive_data(from_board, now)
            else:
                events += self.engine.tick(now)
            out = self.engine.data_to_send()
            if out:
                self.bytes_to_board += len(out)
                self.board.receive_data(out, now)
        for event in events:
            if isinstance(event, CommandSent):
                self.sent_at.append(event.now)
        return self._take(events)

    def _take(self, events: list[Event]) -> list[Event]:
        if self.keep_events:
            self.events += events
        return events
