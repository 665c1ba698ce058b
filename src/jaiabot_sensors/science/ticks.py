"""The board's 32-bit millisecond tick, made monotonic across its wrap."""

from __future__ import annotations

__all__ = ["TICK_WRAP_MS", "TickUnwrap"]

#: The board's tick (``SensorData.time``, §4.7) counts milliseconds in 32 bits
#: and wraps after about 49.7 days (§6.2 #10).
TICK_WRAP_MS = 2**32


class TickUnwrap:
    """One stream's ticks, unwrapped: call it with each raw tick in arrival order.

    A tick more than half the range below the previous one is the counter
    wrapping, and from then on ``TICK_WRAP_MS`` more is added. A smaller step
    back (a late frame, a board reset) is passed on as it is, for the caller
    to judge.
    """

    __slots__ = ("_last", "_offset")

    def __init__(self) -> None:
        self._last: int | None = None
        self._offset = 0

    def __call__(self, tick: int) -> int:
        last = self._last
        if last is not None and last - tick > TICK_WRAP_MS // 2:
            self._offset += TICK_WRAP_MS
        self._last = tick
        return tick + self._offset
