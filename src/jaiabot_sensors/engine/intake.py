"""What the board says: each valid message or rejected one, taken in.

A message's tick goes to the board clock (a reset is handled first), its
unknown fields are counted, then its payload is an announcement, a sample, or
data under a tag this schema lacks.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from google.protobuf.unknown_fields import UnknownFieldSet

from jaiabot_sensors import catalog
from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import (
    BoardReset,
    Event,
    FrameRejected,
    HostState,
    ResetCause,
    Sample,
    SensorInfo,
    SensorState,
    UnknownSensor,
)
from jaiabot_sensors.messages import Metadata, SensorData
from jaiabot_sensors.settings import EngineSettings, SensorKey
from jaiabot_sensors.wire import MessageError, MessageErrorKind

from .clock import BoardClock
from .discovery import Discovery
from .health import Counters
from .host import Host
from .scheduler import SendScheduler
from .sensor_record import SensorRecord
from .sensors import Sensors
from .session import BoardSession

__all__ = ["Intake"]

_log = get_logger("jaiabot_sensors.engine")

H = HostState
S = SensorState

#: Sensor NONE (1): announced by the firmware in every burst after a
#: calibration command and never streamed (§4.11, §4.12); counted, nothing more.
_NONE = catalog.NONE.sensor


class Intake:
    """Takes the board's messages in; owns what only they tell (its version, its resets)."""

    def __init__(
        self,
        settings: EngineSettings,
        *,
        emit: Callable[[Event], None],
        host: Host,
        records: dict[SensorKey, SensorRecord],
        sensors: Sensors,
        discovery: Discovery,
        scheduler: SendScheduler,
        clock: BoardClock,
        session: BoardSession,
        counters: Counters,
    ) -> None:
        self._settings = settings
        self._emit = emit
        self._host = host
        self._records = records
        self._sensors = sensors
        self._discovery = discovery
        self._scheduler = scheduler
        self._clock = clock
        self._session = session
        self._counters = counters
        #: ``payload_board_version`` from the latest announcement, if any.
        self.board_version: int | None = None
        self._last_reset_at = -math.inf

    def message_error(self, err: MessageError, now: float) -> None:
        """A whole frame whose message is not a valid ``SensorData``."""
        self._counters.message_errors[err.kind.value] += 1
        if err.kind is MessageErrorKind.UNKNOWN_SENSOR:
            # A whole, valid announcement of a type this schema lacks: asking
            # again would only bring it again (not a lost announcement).
            self._counters.unknown_sensors += 1
            self._emit(UnknownSensor(now, err.value, err.detail))
        else:
            self._discovery.frame_lost()  # it may have been an announcement
            self._emit(FrameRejected(now, err))

    def message(self, msg: SensorData, now: float) -> None:
        """Take one valid message: the tick, unknown fields, then its payload."""
        tick = msg.time & 0xFFFF_FFFF
        reset = self._clock.frame(tick, now)
        if reset is not None:
            cause, last_tick = reset
            self.board_reset(now, cause, last_tick, tick)
        field = msg.WhichOneof("data")
        self._count_unknown_fields(msg, field)
        if field is None:
            # Only `time`: a payload under a tag this schema lacks (counted by tag above).
            # A board left calibrating streams only its target, an Atlas chip
            # on a known tag: this one streams (§4.12).
            self._session.streams_unknown = True
            self._counters.unknown_sensors += 1
            self._emit(UnknownSensor(now, None, "SensorData with no known payload"))
            return
        if field == "metadata":
            self._metadata(msg.metadata, tick, now)
            return
        key = catalog.key_of_payload(msg, field)
        if key is None:
            # A payload this schema has but no sensor type of the catalog
            # claims: counted by field, never taken for another sensor's.
            count = self._counters.uncatalogued_payloads.get(field, 0)
            self._counters.uncatalogued_payloads[field] = count + 1
            self._counters.unknown_sensors += 1
            self._emit(UnknownSensor(now, None, f"payload {field!r} is in no catalog entry"))
            return
        self._sample(key, msg, tick, now)

    def _count_unknown_fields(self, msg: SensorData, field: str | None) -> None:
        # A field this schema does not know is kept by protobuf as an unknown
        # field of a valid message (§4.12: e.g. a TSYS01 payload under another
        # tag). Count it by tag and warn once per tag, never drop it silently.
        top = UnknownFieldSet(msg)
        for i in range(len(top)):
            self._counters.unknown_field(str(top[i].field_number))
        if field is not None:
            inner = UnknownFieldSet(getattr(msg, field))
            for i in range(len(inner)):
                self._counters.unknown_field(f"{field}.{inner[i].field_number}")

    def _metadata(self, md: Metadata, tick: int, now: float) -> None:
        discovering = self._host.state is H.DISCOVERY
        if md.sensor == _NONE:
            # Announced in every burst once the board has run a calibration
            # command since it booted (§4.11, §4.12); never configured, never
            # waited for. It is the board's word that a calibration ran.
            self._discovery.announcement(None, now, discovering=discovering)
            self._counters.none_announcements += 1
            self._session.board_calibrated = True
            return
        key = SensorKey(md.sensor, md.instance)  # absent instance reads as INSTANCE_1
        self._discovery.announcement(key, now, discovering=discovering)
        info = SensorInfo(
            key=key,
            payload_board_version=(
                md.payload_board_version if md.HasField("payload_board_version") else None
            ),
            init_failed=md.init_failed,
            calibration_confirmation=(
                md.calibration.confirmation if md.calibration.HasField("confirmation") else None
            ),
        )
        if info.payload_board_version is not None:
            self.board_version = info.payload_board_version
        sensor = self._records.get(key)
        # It may have waited in the host as long as its gap (BoardClock).
        solicited = now - self._clock.host_gap <= self._discovery.solicited_until
        if (
            sensor is not None
            and sensor.state is not S.LOST
            and not solicited
            and now - self._last_reset_at > self._settings.solicit_window
        ):
            self.board_reset(now, ResetCause.UNSOLICITED_METADATA, self._clock.max_tick, tick)
        repeated = sensor is not None and sensor.state is not S.LOST
        if sensor is None:
            settings = self._settings.for_sensor(key)
            if (
                (self._session.host_calibrated or self._session.board_calibrated)
                and settings.required
                and key not in self._settings.sensors  # a table of its own: as it says
            ):
                # First heard of after a calibration command (ours, or one the
                # board's NONE tells of; NONE comes first in a burst): the
                # firmware then announces every entry, fitted or not (§4.11).
                # Not a failure if it never streams; a fitted sensor always
                # does, even an empty sub-message when its read fails (§4.7).
                settings = dataclasses.replace(settings, required=False)
            sensor = self._sensors.add(key, settings, info, now)
        calibrating = self._host.state is H.CALIBRATING
        self._sensors.announce(
            sensor, info, now, repeated=repeated, tick=tick, calibrating=calibrating
        )

    def _sample(self, key: SensorKey, msg: SensorData, tick: int, now: float) -> None:
        sensor = self._records.get(key)
        if sensor is not None:
            self._sensors.sample(sensor, msg, tick, now)
            return
        if not self._settings.for_sensor(key).enabled:
            # Disabled and not announced (yet): the board streams every
            # entry after STOP_CALIBRATION, and keeps doing so into the
            # next session (§4.11). Counted, never published.
            self._counters.disabled_samples += 1
            return
        # The board streams a sensor we were not told about (it kept our
        # cfg across a host restart, or STOP_CALIBRATION woke an absent
        # one, §4.8): the data is valid, so pass it on, and ask.
        self._counters.unannounced += 1
        if self._host.state is not H.DISCOVERY and now > self._discovery.solicited_until:
            self._scheduler.want_metadata = True
            self._discovery.solicit(now)
        self._emit(Sample(now, key, tick, msg, None))

    def board_reset(
        self, now: float, cause: ResetCause, last_tick: int | None, new_tick: int
    ) -> None:
        """The board rebooted (``cause``): every cfg is gone, a calibration too."""
        self._counters.resets += 1
        self._last_reset_at = now
        self._emit(BoardReset(now, cause, last_tick, new_tick))
        _log.warning("board_reset", cause=cause.value, last_tick=last_tick, new_tick=new_tick)
        self._scheduler.clear_commands()  # calibration steps are meaningless after a reset
        session = self._session
        session.begin(rebooted=True)
        if session.start_sent_at is not None and now - session.start_sent_at <= (
            self._settings.solicit_window
        ):
            # A START_x left around the reset: the rebooted board may have
            # processed it and stopped every other sensor, ignoring our cfgs
            # until a STOP. Send one first, so that the board's state is known.
            self._scheduler.stop_reason = "after a reset"
        session.start_sent_at = None
        self._sensors.reconfigure_all(now, f"board reset ({cause.value})", None)
        self._host.fire("board_reset", now, f"board reset ({cause.value})")
        # Ask what the rebooted board has (sensors may have failed or
        # recovered), once the cfgs that restart the data have left.
        self._scheduler.want_refresh = True
