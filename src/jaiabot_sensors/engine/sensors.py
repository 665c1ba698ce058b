"""Every (sensor, instance) the board announced: their records, their machine, their timers.

Each sensor's state changes only by a trigger of the sensor table
(:data:`jaiabot_sensors.machines.SENSOR_TRANSITIONS`), fired here; this part
decides *when* a trigger fires (an announcement, a sample, a timer, a
calibration, a reset) and keeps each record's facts in step with it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import (
    Event,
    Sample,
    SensorAnnounced,
    SensorInfo,
    SensorState,
    SensorStateChanged,
)
from jaiabot_sensors.machines import fire, sensor_machine
from jaiabot_sensors.messages import SensorData
from jaiabot_sensors.settings import EngineSettings, SensorKey, SensorSettings

from .clock import BoardClock
from .health import Counters
from .scheduler import SendScheduler
from .sensor_record import SensorRecord
from .session import BoardSession
from .timers import Timer

__all__ = ["Sensors"]

_log = get_logger("jaiabot_sensors.engine")

S = SensorState

_CALIBRATION_PERIOD_MS = 1000  # START_x puts the target at 1 Hz (§4.8)


class Sensors:
    """The records of the announced sensors, keyed by (sensor, instance)."""

    def __init__(
        self,
        settings: EngineSettings,
        *,
        records: dict[SensorKey, SensorRecord],
        emit: Callable[[Event], None],
        scheduler: SendScheduler,
        session: BoardSession,
        clock: BoardClock,
        counters: Counters,
    ) -> None:
        self._settings = settings
        self._emit = emit
        self._scheduler = scheduler
        self._session = session
        self._clock = clock
        self._counters = counters
        self._machine = sensor_machine()
        #: Every sensor announced since the engine was made, in the order first heard.
        self.records = records

    # ------------------------------------------------------------------ triggers

    def fire(self, sensor: SensorRecord, trigger: str, now: float, reason: str) -> bool:
        """Fire ``trigger`` on one sensor; True if its state changed."""
        old = sensor.state
        if fire(self._machine, sensor.key, sensor, trigger):
            self._changed(sensor, old, now, reason)
            return True
        return False

    def _changed(
        self, sensor: SensorRecord, old: SensorState | None, now: float, reason: str
    ) -> None:
        self._emit(SensorStateChanged(now, sensor.key, old, sensor.state, reason))
        _log.info(
            "sensor_state",
            sensor=str(sensor.key),
            old=old.value if old else None,
            new=sensor.state.value,
            reason=reason,
        )

    # ------------------------------------------------------------------ board's word

    def add(
        self, key: SensorKey, settings: SensorSettings, info: SensorInfo, now: float
    ) -> SensorRecord:
        """A sensor first announced at ``now``: ANNOUNCED."""
        sensor = SensorRecord(key, settings, info)
        self._machine.add_model(sensor)
        self.records[key] = sensor
        self._changed(sensor, None, now, "announced")
        return sensor

    def announce(
        self,
        sensor: SensorRecord,
        info: SensorInfo,
        now: float,
        *,
        repeated: bool,
        tick: int,
        calibrating: bool,
    ) -> None:
        """The board announced ``sensor`` (again) at ``now``; its cfg is queued if due."""
        sensor.info = info
        sensor.init_failed = info.init_failed
        self._emit(SensorAnnounced(now, info, repeated, tick))
        if not sensor.settings.enabled:
            if sensor.state is S.ANNOUNCED:
                self.fire(sensor, "disable", now, "disabled in settings")
            return
        if info.init_failed:
            self._scheduler.cancel_cfg(sensor)
            sensor.retry_at = None  # no slow retry either: no cfg is sent to it
            self.fire(sensor, "announce_failed", now, "board reports init_failed")
            return
        if sensor.state in (S.LOST, S.FAILED):
            # Back after a loss, or announced healthy after init_failed or
            # unanswered cfgs: a fresh start for this sensor.
            sensor.fresh_start()
            self.fire(sensor, "announce", now, "announced")
        else:
            self.fire(sensor, "announce", now, "announced again")
        if sensor.state is S.ANNOUNCED and not calibrating:
            self._scheduler.queue_cfg(sensor)

    def sample(self, sensor: SensorRecord, msg: SensorData, tick: int, now: float) -> None:
        """A sample of an announced sensor: counted, measured, published unless DISABLED."""
        state = sensor.state
        if state is S.DISABLED:
            sensor.samples += 1
            self._counters.disabled_samples += 1
            return
        if state is S.STREAMING:
            sensor.measure(tick)
        else:
            if sensor.gap_from is not None:
                slack = self._settings.reset_tolerance + self._clock.host_gap
                sensor.close_gap(tick, now, self._counters.resets, slack)
            sensor.last_tick = tick
        sensor.last_sample_at = now
        sensor.samples += 1
        # A sample proves a cfg worked; the table's conditions say when it
        # does not (ours has not left yet, or the board reports init_failed).
        if self.fire(sensor, "sample", now, "first sample"):
            sensor.cfg_attempts = 0
            sensor.retry_at = None
            sensor.ewma_period_ms = None
            sensor.deltas.clear()
            self._scheduler.cancel_cfg(sensor)
        self._emit(Sample(now, sensor.key, tick, msg, sensor.info))

    # ------------------------------------------------------------------ all at once

    def reconfigure_all(self, now: float, reason: str, period_ms: int | None) -> None:
        """The board forgot or overrode every cfg: send each one again.

        ``period_ms`` is what the board runs every sensor at until its cfg
        arrives (10 Hz after STOP_CALIBRATION), or None for "nothing" (reset).
        """
        for sensor in self.records.values():
            if period_ms is None:
                sensor.open_gap(self._counters.resets)  # a reset: data stopped unasked
            sensor.restart_rate()
            sensor.period_ms = period_ms or sensor.settings.period_ms
            if sensor.state in (S.DISABLED, S.LOST):
                continue
            self.fire(sensor, "reconfigure", now, reason)
            if sensor.state is S.FAILED:
                continue  # the board reports init_failed: the table keeps it FAILED
            sensor.fresh_start()
            self._scheduler.queue_cfg(sensor)

    def lose_all(self, now: float, reason: str) -> None:
        """The link or the board went: nothing is known until each is announced again."""
        # Its cfg attempts and retry start afresh when it is announced again;
        # the caller clears the send queue.
        for sensor in self.records.values():
            sensor.open_gap(self._counters.resets)
            sensor.restart_rate()
            sensor.period_ms = sensor.settings.period_ms
            self.fire(sensor, "lose", now, reason)

    def calibration_started(self, target: int, name: str, now: float) -> None:
        """START_x left: the board slows ``target`` to 1 Hz and stops every other sensor."""
        for s in self.records.values():
            s.gap_from = None  # stopped, or slowed to 1 Hz, as we asked: no loss
            if s.key.sensor == target:
                s.period_ms = _CALIBRATION_PERIOD_MS
                s.restart_rate()
                if s.state is S.STOPPED:
                    # Stopped by an earlier START for another chip: the
                    # board streams it again now, at 1 Hz; no cfg of ours
                    # goes out until STOP_CALIBRATION.
                    s.cfg_owed = False
                    self.fire(s, "reconfigure", now, f"{name} sent")
            else:
                self.fire(s, "stop", now, f"{name} sent")

    def expecting_data(self) -> bool:
        """Some sensor streams (or did, and is stale): the board should be sending."""
        return any(s.state in (S.STREAMING, S.STALE) for s in self.records.values())

    def lost(self) -> set[SensorKey]:
        return {k for k, s in self.records.items() if s.state is S.LOST}

    # ------------------------------------------------------------------ timers

    def timers(self, *, calibrating: bool) -> Iterator[Timer]:
        """Each sensor's timer, if it has one: stale, cfg unanswered, slow retry.

        A sensor whose cfg waits in the send queue has none (the scheduler's
        covers it); while calibrating, no cfg goes out, so only a streaming
        sensor's stale timer runs.
        """
        # Read lazily: each timer's action runs before the next is judged. No
        # action adds or drops a record (that happens on announcements and
        # losses only), so the dict is iterated as it is, without a copy.
        for s in self.records.values():
            if self._scheduler.cfg_queued(s.key):
                continue
            state = s.state
            if state is S.STREAMING:
                if s.last_sample_at is not None:
                    due = s.last_sample_at + s.settings.stale_timeout(s.period_ms)
                    yield Timer(due, partial(self._stale, s, calibrating))
            elif calibrating:
                continue
            elif state in (S.CONFIGURING, S.STALE, S.SILENT):
                if s.cfg_sent_at is None:
                    continue
                if state is S.SILENT and s.cfg_attempts >= s.settings.max_cfg_attempts:
                    continue  # announced, no data: no more cfgs
                yield Timer(s.cfg_sent_at + s.response_timeout(), partial(self._unanswered, s))
            elif state is S.FAILED and s.retry_at is not None:
                yield Timer(s.retry_at, partial(self._retry, s))

    def _stale(self, s: SensorRecord, calibrating: bool, now: float) -> None:
        assert s.last_sample_at is not None
        s.open_gap(self._counters.resets)
        self.fire(s, "stale", now, f"no sample for {now - s.last_sample_at:.1f} s")
        s.cfg_attempts = 0
        if not calibrating:
            self._scheduler.queue_cfg(s)

    def _unanswered(self, s: SensorRecord, now: float) -> None:
        """Its cfg had no sample in time: send it again, or give up."""
        configuring = s.state is S.CONFIGURING
        if configuring:
            # A STOP, if one goes, leaves before the cfg queued below.
            self._stop_if_left_calibrating(s)
        if configuring and not s.settings.required:
            # Optional: announced, no data, even before its last cfg.
            self.fire(s, "no_data", now, "optional; no sample after its cfg")
        elif s.cfg_attempts >= s.settings.max_cfg_attempts:
            s.retry_at = now + s.settings.failed_retry_interval
            self.fire(s, "give_up", now, f"no sample after {s.cfg_attempts} cfg(s)")
        if s.cfg_attempts < s.settings.max_cfg_attempts:
            self._scheduler.queue_cfg(s)

    def _retry(self, s: SensorRecord, now: float) -> None:
        s.retry_at = None
        # One more try; unanswered, it gives up again at once.
        s.cfg_attempts = s.settings.max_cfg_attempts - 1
        self._scheduler.queue_cfg(s)

    def _stop_if_left_calibrating(self, sensor: SensorRecord) -> None:
        """A cfg went unanswered: end the calibration the board may have been left in.

        The diagnosis is :meth:`BoardSession.left_calibrating`'s; the STOP is
        sent once per board session, ahead of everything. Called only outside
        CALIBRATING (no cfg timer runs then).
        """
        if self._scheduler.stop_reason is not None:
            return  # a STOP waits already
        required = self._settings.for_sensor(sensor.key).required  # as configured
        detail = self._session.left_calibrating(sensor, required=required)
        if detail is None:
            return
        self._counters.calibrations_ended += 1
        self._scheduler.stop_reason = "ending a calibration the board may have been left in"
        _log.warning(
            "board_left_calibrating",
            sensor=str(sensor.key),
            none_announced=self._session.board_calibrated,
            detail=f"{detail}: sending STOP_CALIBRATION",
        )
