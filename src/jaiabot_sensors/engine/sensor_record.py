"""The engine's record of one (sensor, instance): its cfgs, its samples, its rate and losses."""

from __future__ import annotations

from collections import deque

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import SensorInfo, SensorState
from jaiabot_sensors.machines import SensorModel
from jaiabot_sensors.settings import SensorKey, SensorSettings

__all__ = ["SensorRecord"]

_log = get_logger("jaiabot_sensors.engine")

S = SensorState

#: Tick deltas kept per sensor to estimate the period the board really runs.
_RATE_WINDOW = 7


class SensorRecord(SensorModel):
    """What the engine knows of one (sensor, instance), besides its state."""

    def __init__(self, key: SensorKey, settings: SensorSettings, info: SensorInfo) -> None:
        self.key = key
        self.settings = settings
        #: The board's latest announcement of it.
        self.info = info
        # init_failed and cfg_owed (SensorModel) are what the table's
        # conditions read: whether a sample counts, whether it is reconfigured.
        self.init_failed = False
        self.cfg_owed = True
        self.cfg_attempts = 0
        self.cfg_sent_at: float | None = None
        self.retry_at: float | None = None
        self.cfgs_sent = 0
        self.period_ms = settings.period_ms
        self.last_sample_at: float | None = None
        self.last_tick: int | None = None
        self.samples = 0
        self.samples_lost = 0
        self.ewma_period_ms: float | None = None
        # The board's own tick deltas: the period it really delivers (§4.11:
        # a P2 board delivers less than asked) decides what counts as a loss.
        self.deltas: deque[int] = deque(maxlen=_RATE_WINDOW)
        # Longest interval (ms) between two samples, gaps of unplugs and resets included.
        self.longest_gap_ms: int | None = None
        # An interruption it did not ask for (stale, unplug, silence, reset)
        # began after this sample: (its tick, its host time, the period the
        # board delivered then, the engine's reset count). Closed by the next
        # sample, which counts what the gap cost.
        self.gap_from: tuple[int | None, float, float, int] | None = None

    def fresh_start(self) -> None:
        """Its cfg is owed again from none tried (back after a loss, a reset, a STOP)."""
        self.cfg_attempts = 0
        self.retry_at = None
        self.cfg_owed = True

    def restart_rate(self) -> None:
        """The board's period changes (a cfg, a calibration, a reset): measure afresh."""
        self.last_tick = None
        self.deltas.clear()
        self.ewma_period_ms = None

    def response_timeout(self) -> float:
        # Exponential backoff on unanswered cfgs: 3, 6, 12, ... s by default.
        return self.settings.first_sample_timeout * 2.0 ** max(0, self.cfg_attempts - 1)

    def measure(self, tick: int) -> None:
        """Rate and loss from the board's ticks, at the period it really delivers.

        The asked period is only an upper bound on the rate (a P2 board with
        five sensors at 10 Hz delivers about 7.3 Hz, §4.11): a gap is a tick
        delta of 1.5 or more times the median of the recent deltas, and only a
        gap counts samples lost.
        """
        last = self.last_tick
        if last is None:
            self.last_tick = tick
            return
        delta = (tick - last) & 0xFFFF_FFFF
        if not 0 < delta < 2**31:
            return  # a repeat, or a tick from before the last one (a delayed frame)
        self.last_tick = tick
        deltas = self.deltas
        # A delta of 1.5 typical periods or more (round() >= 2) is a gap.
        missed = max(0, round(delta / sorted(deltas)[len(deltas) // 2]) - 1) if deltas else 0
        deltas.append(delta)
        self.samples_lost += missed
        if self.longest_gap_ms is None or delta > self.longest_gap_ms:
            self.longest_gap_ms = delta
        # Samples lost do not count towards the period the board delivers.
        period = delta / (missed + 1)
        ewma = self.ewma_period_ms
        self.ewma_period_ms = period if ewma is None else ewma + 0.2 * (period - ewma)

    def open_gap(self, resets: int) -> None:
        """Its data stops without our asking: remember where, to count the loss.

        ``resets``: the engine's count of board resets so far.
        """
        if self.gap_from is not None or self.last_sample_at is None:
            return
        if self.state not in (S.STREAMING, S.STALE, S.CONFIGURING):
            return
        deltas = self.deltas
        # The period the board delivered (not the asked one, §4.11), else the asked one.
        period = float(sorted(deltas)[len(deltas) // 2]) if deltas else float(self.period_ms)
        self.gap_from = (self.last_tick, self.last_sample_at, period, resets)

    def close_gap(self, tick: int, now: float, resets: int, slack_s: float) -> None:
        """The first sample after an interruption: count the samples it cost.

        By the board's ticks when they run on across the gap (an unplug, a
        stale stream, a host pause); by the host's clock when the board
        restarted in between (a reset was seen, or the tick advanced less than
        the host's clock allows), the tick having started again. ``slack_s``:
        how far the tick may differ from the host's clock and still have run
        on (the latency the reset tolerance allows, and what the host's own
        gap hid).
        """
        assert self.gap_from is not None
        last_tick, last_at, period, resets_then = self.gap_from
        self.gap_from = None
        host_ms = (now - last_at) * 1000.0
        delta = (tick - last_tick) & 0xFFFF_FFFF if last_tick is not None else None
        # The tick ran on if it advanced as the host's clock did, give or take
        # the slack (a board that power-cycled while unplugged restarts it: less).
        slack_ms = slack_s * 1000.0
        by_ticks = (
            delta is not None
            and resets_then == resets
            and 0 < delta < 2**31
            and host_ms - slack_ms <= delta <= host_ms + slack_ms
        )
        gap_ms = float(delta) if by_ticks and delta is not None else max(0.0, host_ms)
        missed = max(0, round(gap_ms / period) - 1) if period > 0 else 0
        self.samples_lost += missed
        gap = round(gap_ms)
        if self.longest_gap_ms is None or gap > self.longest_gap_ms:
            self.longest_gap_ms = gap
        if missed:
            _log.info(
                "samples_lost",
                sensor=str(self.key),
                lost=missed,
                gap_s=round(gap_ms / 1000.0, 3),
                basis="board ticks" if by_ticks else "host clock (the board restarted)",
            )
