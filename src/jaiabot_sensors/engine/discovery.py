"""Discovery: asking the board what it has, until it has said, and asking again if it missed one.

The board sends no count of its sensors: discovery ends a quiet period after
the last announcement, asks again with a backoff while nothing comes, and
repeats the request (bounded by ``discovery_retries``) when a sensor was
probably missed. The periodic metadata refresh and the solicit window (how
long an answer to our request may take, so that it is not taken for a board
reset) are here too.
"""

from __future__ import annotations

import math

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.settings import EngineSettings, SensorKey

from .scheduler import SendScheduler

__all__ = ["Discovery"]

_log = get_logger("jaiabot_sensors.engine")


class Discovery:
    """The metadata requests' timing, and what their answers brought."""

    def __init__(self, settings: EngineSettings, scheduler: SendScheduler) -> None:
        self._settings = settings
        self._scheduler = scheduler
        self._interval = settings.discovery_backoff[0]
        #: When to ask again while nothing was announced (DISCOVERY only).
        self.next_ask_at: float | None = None
        #: The latest announcement of this discovery: the quiet period runs from it.
        self.last_announce_at: float | None = None
        #: The next periodic metadata refresh (None: none scheduled).
        self.next_refresh_at: float | None = None
        #: Until when an announcement answers a request of ours (or a calibration command).
        self.solicited_until = -math.inf
        # Keys announced since the current discovery began, frame errors seen
        # then, and the metadata requests it may still repeat (specs/protocol.md §4).
        self._heard: set[SensorKey] = set()
        self._heard_before: set[SensorKey] = set()
        self._errors = 0
        self._retries_left = 0
        # A repeated request waits to be sent, then its answer for solicit_window.
        self._recheck_pending = False
        #: When the answer to a repeated request has had its time.
        self.recheck_at: float | None = None

    @property
    def heard(self) -> int:
        return len(self._heard)

    def start(self, now: float) -> None:
        """A discovery begins: the first ask goes now, the timer is for the next."""
        first, most = self._settings.discovery_backoff
        self.next_ask_at = now + first
        self._interval = min(first * 2, most)
        self.last_announce_at = None
        self.next_refresh_at = None
        self._scheduler.want_metadata = True
        self._heard = set()
        self._heard_before = set()
        self._errors = 0
        self._retries_left = self._settings.discovery_retries
        self._recheck_pending = False
        self.recheck_at = None

    def ask_again(self, now: float) -> None:
        """Nothing was announced since the last ask: ask again, and wait longer next time."""
        self._scheduler.want_metadata = True
        self._heard = set()
        self._errors = 0
        self.next_ask_at = now + self._interval
        self._interval = min(self._interval * 2, self._settings.discovery_backoff[1])

    def ended(self, now: float, expected: set[SensorKey]) -> None:
        """The quiet period passed: discovery is over (the host is told by the caller)."""
        self.last_announce_at = None
        self.next_ask_at = None
        self.schedule_refresh(now)
        self.check(expected)

    def announcement(self, key: SensorKey | None, now: float, *, discovering: bool) -> None:
        """A metadata frame at ``now``; ``key`` is its sensor's (None for NONE)."""
        if discovering:
            self.last_announce_at = now
        if key is not None:
            self._heard.add(key)

    def frame_lost(self) -> None:
        """A frame was lost to corruption: it may have been an announcement."""
        self._errors += 1

    def solicit(self, now: float) -> None:
        """A request that the board answers with metadata left at ``now``."""
        self.solicited_until = now + self._settings.solicit_window

    def note_solicited(self, now: float) -> None:
        """Such a request reached the board at ``now`` without us sending it."""
        self.solicited_until = max(self.solicited_until, now + self._settings.solicit_window)

    def metadata_sent(self, now: float, *, discovering: bool) -> None:
        self.solicit(now)
        if self._recheck_pending and not discovering:
            # What answers this request and was not heard before it left
            # was missing from the earlier burst(s).
            self._recheck_pending = False
            self.recheck_at = now + self._settings.solicit_window
            self._heard_before = set(self._heard)

    def schedule_refresh(self, now: float) -> None:
        interval = self._settings.metadata_refresh_interval
        self.next_refresh_at = now + interval if interval > 0 else None

    def refresh(self, now: float) -> None:
        """The periodic refresh is due: ask (after the cfgs), and schedule the next."""
        self._scheduler.want_refresh = True
        self.schedule_refresh(now)

    def check(self, expected: set[SensorKey]) -> None:
        """Discovery is over: ask again at once if a sensor was probably missed.

        Missed: one of ``expected`` (known before and LOST now, or listed in
        the settings and enabled) was not heard; or a frame was lost to
        corruption during the burst (it may have been an announcement).
        Bounded by ``discovery_retries``; paced as always. A second burst that
        brings a sensor missing from the first is a loss too, so the check
        runs again after each repeat.
        """
        repeat = self.recheck_at is not None
        self.recheck_at = None
        missing = expected - self._heard
        late = self._heard - self._heard_before if repeat else set()  # in a repeat's burst only
        errors = self._errors
        self._errors = 0
        if not (missing or errors or late) or self._retries_left <= 0:
            return
        self._retries_left -= 1
        self._scheduler.want_metadata = True
        self._recheck_pending = True
        _log.info(
            "discovery_repeated",
            missing=sorted(str(k) for k in missing),
            late=sorted(str(k) for k in late),
            frame_errors=errors,
        )
