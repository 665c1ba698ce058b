"""The board's 32-bit millisecond tick, made monotonic across its wrap."""

from __future__ import annotations

__all__ = ["TICK_WRAP_MS", "TickUnwrap", "tick_step"]

#: The board's tick (``SensorData.time``, §4.7) counts milliseconds in 32 bits
#: and wraps after about 49.7 days (§6.2 #10).
TICK_WRAP_MS = 2**32
_HALF = TICK_WRAP_MS // 2


def tick_step(tick: int, then: int) -> int:
    """Milliseconds from tick ``then`` to ``tick``: the shorter way round the
    32-bit wrap, signed, in [-2**31, 2**31)."""
    return (tick - then + _HALF) % TICK_WRAP_MS - _HALF


class TickUnwrap:
    """One stream's ticks, unwrapped: call it with each raw tick in arrival order.

    Each tick is read as the shorter step from the latest tick so far,
    modulo the range: forward (across the wrap, if it wrapped) or back (a
    late frame, a board reset), by at most half the range (24.8 days). So a
    late frame from before a wrap unwraps to where it belongs, and only a
    forward step moves the latest tick on. A board reset is for the caller
    to judge (its ticks come out as steps back until they pass the latest).
    """

    __slots__ = ("_last", "_unwrapped")

    def __init__(self) -> None:
        self._last: int | None = None
        self._unwrapped = 0

    @property
    def latest(self) -> int | None:
        """The latest tick so far, unwrapped; None before the first."""
        return None if self._last is None else self._unwrapped

    def __call__(self, tick: int) -> int:
        last = self._last
        if last is None:
            self._last = self._unwrapped = tick
            return tick
        step = tick_step(tick, last)
        unwrapped = self._unwrapped + step
        if step > 0:
            self._last, self._unwrapped = tick, unwrapped
        return unwrapped
