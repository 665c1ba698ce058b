"""The one rule that maps the board's tick to UTC (``specs/time.md``).

The board stamps every sample with its own millisecond tick (``SensorData.time``,
§1.1, §4.7): a good clock *within* one run of the firmware, but with no
date, restarting at every reset and wrapping after 49.7 days. The host knows
UTC only as the wall-clock time it *received* a frame, which is late by the
line, the USB adapter, the reader's batching and, worst, by whatever sat in a
buffer before the port was opened (a backlog) or while the host was paused.

:class:`Timebase` joins the two, per **epoch** (one run of the board's tick:
from a port opening or a detected reset to the next one):

* every sample's *delay candidate* ``d = host_receive_time - tick / 1000``
  bounds the offset from above: a frame is never received before it was
  sent, so ``offset <= d`` for every sample. The offset used is the smallest
  ``d`` seen so far in the epoch: the freshest frame's, the one that waited
  least. A backlog (old frames read in a burst at connect) has large ``d``
  and does not set it once fresh frames, arriving at line pace, have come.
* the first records of an epoch are **held** until the epoch has
  :data:`SETTLE_S` seconds of host time behind it (or :data:`MAX_HELD` records
  are held): by then fresh data has arrived and the held records, a backlog
  included, are stamped from the fresh anchor, i.e. dated by their own ticks
  (their age is the tick distance to the fresh data), not by when they were
  read.
* ``utc = tick / 1000 + offset``, never less than the previous stamp of the
  epoch: monotone within an epoch and never later than the host receive
  time of the sample it came from (``offset <= d``).

It is pure (no clock, no I/O): the live printer, the ``--output`` JSON Lines
reader and the capture replay feed it the same (tick, host time, epoch)
inputs and get the same times.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

from jaiabot_sensors.ticks import TickUnwrap

__all__ = ["LATE_S", "MAX_HELD", "SETTLE_S", "Stamped", "Timebase", "TimebaseStats"]

T = TypeVar("T")

#: Host seconds of data an epoch needs before its records are stamped: long
#: enough for a backlog read at connect (bounded by the adapter's and the
#: kernel's buffers, drained at USB speed in well under a second) to be
#: followed by fresh frames.
SETTLE_S = 2.0
#: Records held at most while an epoch settles (a bound, as every buffer); past
#: it the epoch is taken as settled on what it has.
MAX_HELD = 4096
#: A record stamped more than this before its host receive time counts as
#: ``late`` (a backlog, or a host that was paused).
LATE_S = 1.0


@dataclass(frozen=True, slots=True)
class Stamped(Generic[T]):
    """An item with its UTC time (Unix seconds) and its epoch number (1 = first)."""

    item: T
    utc: float
    epoch: int


@dataclass(frozen=True, slots=True)
class TimebaseStats:
    """Counters: epochs started, items stamped, ``late`` ones (> :data:`LATE_S`
    before their receipt), epochs settled early because :data:`MAX_HELD` was hit."""

    epochs: int
    stamped: int
    late: int
    forced: int


class Timebase(Generic[T]):
    """Board tick -> UTC, epoch by epoch (module docstring).

    Call :meth:`sample` with every sample's raw tick and host receive time,
    :meth:`place` with each item (a record) to stamp, :meth:`restart` when
    the tick may restart (port opened, board reset) and :meth:`finish` at the
    end of the input; :meth:`take` returns the items stamped so far, in order.

    Args:
        settle: host seconds an epoch's first records are held
            (:data:`SETTLE_S`); 0 stamps from the first sample on.
        max_held: the bound on held items (:data:`MAX_HELD`).
    """

    __slots__ = (
        "_epoch",
        "_first_host",
        "_forced",
        "_held",
        "_last_utc",
        "_late",
        "_max_held",
        "_offset",
        "_out",
        "_settle",
        "_settled",
        "_stamped",
        "_unwrap",
    )

    def __init__(self, *, settle: float = SETTLE_S, max_held: int = MAX_HELD) -> None:
        if not (math.isfinite(settle) and settle >= 0):
            raise ValueError(f"settle must be a finite number >= 0, got {settle!r}")
        if max_held < 1:
            raise ValueError(f"max_held must be >= 1, got {max_held!r}")
        self._settle = settle
        self._max_held = max_held
        self._out: deque[Stamped[T]] = deque()
        self._epoch = 0
        self._stamped = self._late = self._forced = 0
        self._begin()

    def _begin(self) -> None:
        self._epoch += 1
        self._unwrap = TickUnwrap()
        self._offset: float | None = None
        self._first_host: float | None = None
        self._settled = False
        self._held: list[tuple[T, int, float]] = []
        self._last_utc = -math.inf

    @property
    def epoch(self) -> int:
        """The current epoch's number: 1 for the first, +1 at each :meth:`restart`."""
        return self._epoch

    @property
    def offset(self) -> float | None:
        """UTC minus tick seconds in this epoch so far; None before a sample with a host time."""
        return self._offset

    def stats(self) -> TimebaseStats:
        return TimebaseStats(self._epoch, self._stamped, self._late, self._forced)

    def sample(self, mcu_time_ms: int, host_time: float) -> int:
        """One sample's raw 32-bit tick and host receive time (s); returns the tick unwrapped.

        A non-finite host time (unknown) unwraps the tick but anchors nothing.
        """
        tick = self._unwrap(mcu_time_ms)
        if math.isfinite(host_time):
            d = host_time - tick / 1000.0
            if self._offset is None or d < self._offset:
                self._offset = d
            if self._first_host is None:
                self._first_host = host_time
            if not self._settled and host_time - self._first_host >= self._settle:
                self._release()
        return tick

    def place(self, item: T, tick: int, host_time: float = math.nan) -> None:
        """An item at an (unwrapped) tick, received at ``host_time``: held or stamped now."""
        if self._settled:
            self._stamp(item, tick, host_time)
            return
        self._held.append((item, tick, host_time))
        if len(self._held) >= self._max_held:
            self._forced += 1
            self._release()

    def restart(self) -> None:
        """The tick may start afresh (port opened, board reset): stamp what is held, new epoch."""
        self._release()
        self._begin()

    def finish(self) -> None:
        """End of input: stamp what is held on what the epoch has."""
        self._release()

    def take(self) -> list[Stamped[T]]:
        """The items stamped since the last call, in the order they were placed."""
        out = list(self._out)
        self._out.clear()
        return out

    def _release(self) -> None:
        self._settled = True
        held, self._held = self._held, []
        for item, tick, host in held:
            self._stamp(item, tick, host)

    def _stamp(self, item: T, tick: int, host_time: float) -> None:
        if self._offset is None:
            utc = math.nan  # no host time at all: nothing to anchor on
        else:
            utc = max(tick / 1000.0 + self._offset, self._last_utc)
            self._last_utc = utc
        self._stamped += 1
        if host_time - utc > LATE_S:
            self._late += 1
        self._out.append(Stamped(item, utc, self._epoch))
