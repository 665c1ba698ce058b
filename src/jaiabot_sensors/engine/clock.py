"""The board's clock as the host sees it: its boot time, its tick's wraps, its resets.

The board's tick is ms since it booted (§6.2 #10). Each frame gives an
estimate of the boot time, ``now - tick``; latency only ever makes it later,
so the running minimum is the best estimate. A reset (the tick went back, or
started again while we were not looking) moves the estimate later by far more
than any latency. A 32-bit wrap moves it by exactly 2**32 ms, which is not a
reset.

The host's own pauses are part of the picture: bytes read after the host was
not running (a SIGSTOP, a suspend, a starved reader, a backlog read in several
pieces) waited that long in its buffer, so they may look older than they are.
"""

from __future__ import annotations

from jaiabot_sensors.events import ResetCause

__all__ = ["FULL_READ", "BoardClock"]

_WRAP_S = 2**32 / 1000.0  # the board's 32-bit ms tick wraps after this many seconds
#: Bytes a second the board's line carries at most: 115200 baud, 10 bits a
#: byte (specs/protocol.md §2.1). N bytes read at once took at least N / this
#: to arrive, so the first of them is at least that old.
_LINE_BYTES_PER_S = 115_200 / 10
#: Bytes given to one :meth:`Engine.receive_data` at or above which the host
#: may have left more waiting: a tty hands over at most its line discipline's
#: 4 kB per read. The bytes of the next input may then be as old as those of
#: the last input that found the port drained (specs/protocol.md §4).
FULL_READ = 4000


class BoardClock:
    """Boot-time estimate and tick unwrapping of one board, and the host's gaps.

    Args:
        reset_tolerance: seconds of latency a frame may have before a later
            boot time counts as a reset.
    """

    def __init__(self, reset_tolerance: float) -> None:
        self._tolerance = reset_tolerance
        self._boot_est: float | None = None
        self._wraps = 0
        #: The board's latest tick (None before the first frame of a port opening).
        self.max_tick: int | None = None
        #: Host time of the latest valid frame.
        self.last_frame_at: float | None = None
        self._opened_at: float | None = None
        # The last input after which nothing was left waiting in the host (a
        # tick, or bytes fewer than FULL_READ), and how long before this input
        # it was: the bytes given now may have waited in the host that long.
        self._drained_at: float | None = None
        #: How long the bytes of the current input may have waited in the host.
        self.host_gap = 0.0

    def port_opened(self, now: float) -> None:
        """The port opened at ``now``: a board we know nothing of, whose first frame sets it."""
        self._opened_at = now
        self._boot_est = None
        self.max_tick = None
        self._wraps = 0
        self.last_frame_at = None

    def heard_since(self) -> float | None:
        """Since when the board has said nothing: its latest valid frame, or the port opening."""
        return self.last_frame_at if self.last_frame_at is not None else self._opened_at

    def bytes_read(self, n: int, now: float) -> None:
        """``n`` bytes came at ``now``; how long may the oldest have waited in the host?"""
        last = self._drained_at
        gap = max(0.0, now - last) if last is not None else 0.0
        # Since the host last had nothing waiting (a host paused, not
        # scheduled, still reading a backlog), or as long as the line needs
        # to carry them, if longer.
        self.host_gap = max(gap, n / _LINE_BYTES_PER_S)

    def input_done(self, now: float, *, drained: bool) -> None:
        """The input of ``now`` is taken; ``drained``: nothing was left waiting."""
        if drained:
            self._drained_at = now
        self.host_gap = 0.0

    def frame(self, tick: int, now: float) -> tuple[ResetCause, int | None] | None:
        """A valid frame's tick (32 bits) at ``now``: the reset it shows, if any.

        Returns ``(cause, the tick before it)`` for a reset, else None.
        """
        self.last_frame_at = now
        est = now - (tick + self._wraps * 2**32) / 1000.0
        if self._boot_est is None:
            self._boot_est = est
            self.max_tick = tick
            return None
        jump = est - self._boot_est
        tolerance = self._tolerance
        wrapped = jump > tolerance and abs(jump - _WRAP_S) <= tolerance
        if wrapped:
            self._wraps += 1
            est -= _WRAP_S
            jump -= _WRAP_S
        last = self.max_tick
        # A tick that fell is a reset whatever the host did meanwhile (frames
        # come in order; the Bar30's is 44 ms older than its frame, §4.11).
        fell = not wrapped and last is not None and last - tick > tolerance * 1000
        # A later boot time with a tick that went on is a reset only beyond
        # what the host's own gap explains, on top of the latency the
        # tolerance is for (specs/protocol.md §4).
        self.max_tick = tick
        if fell or jump > tolerance + self.host_gap:
            self._boot_est = est
            return (ResetCause.TICK_BACKWARDS if fell else ResetCause.TICK_RESTARTED), last
        self._boot_est = min(self._boot_est, est)
        return None
