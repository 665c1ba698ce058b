"""The engine: the parts of the host side of the link, composed. Sans-I/O.

Bytes and time go in, events and bytes come out (STYLE.md §1)::

    engine = Engine(settings)
    events = engine.connection_made(now)
    events += engine.receive_data(chunk, now)    # whatever the port returned
    events += engine.tick(now)                    # timers; call by next_deadline()
    port.write(engine.data_to_send())             # at most one frame per ~1.1 s

The engine never reads a clock, never sleeps, never touches a port. Every
input method runs the timers due at ``now`` and the send scheduler, so the
caller only has to call :meth:`Engine.tick` when nothing else happens before
:meth:`Engine.next_deadline`.

The two state tables live in :mod:`jaiabot_sensors.machines`, and every state
changes only by their triggers: the host's here (:meth:`Engine._host_fire`),
each sensor's in :class:`~jaiabot_sensors.engine.sensors.Sensors`. The parts
decide when a trigger fires. Recovery rules and timing constants are in
``specs/protocol.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from functools import partial
from itertools import chain
from typing import Final

from google.protobuf.unknown_fields import UnknownFieldSet

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import (
    BoardReset,
    Event,
    FrameRejected,
    HostState,
    HostStateChanged,
    ResetCause,
    Sample,
    SensorInfo,
    SensorState,
    UnknownSensor,
)
from jaiabot_sensors.machines import HostModel, ProtocolStateError, fire, host_machine
from jaiabot_sensors.messages import (
    CalibrationType,
    CompensationType,
    Metadata,
    Sensor,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.settings import EngineSettings, SensorKey
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    FrameErrorKind,
    MessageError,
    MessageErrorKind,
    decode_sensor_data,
)

from .clock import FULL_READ, BoardClock
from .commands import (
    START_TARGETS,
    STOP,
    CommandRefused,
    bootloader_request,
    calibration_request,
    check_version,
    compensation_request,
    enum_name,
)
from .discovery import Discovery
from .fields import sample_key
from .health import Counters, EngineHealth
from .record import SensorRecord
from .scheduler import Outgoing, Request, SendScheduler
from .sensors import Sensors
from .session import BoardSession
from .timers import Timer, earliest, run_due

__all__ = ["Engine"]

_log = get_logger("jaiabot_sensors.engine")

H = HostState
S = SensorState

#: States that need nothing more from the host for it to be STREAMING.
_S_SETTLED = (S.DISABLED, S.FAILED, S.LOST, S.SILENT)

_BOARD_DEFAULT_PERIOD_MS = 100  # STOP_CALIBRATION puts every sensor at 10 Hz (§4.8)

#: Sensor NONE (1): announced by the firmware in every burst after a
#: calibration command and never streamed (§4.11, §4.12); counted, nothing more.
_NONE = Sensor.Value("NONE")

#: Frame errors that may have been a lost announcement (discovery asks again):
#: not an empty frame (two delimiters) nor the text before a recovered frame.
_MAY_HIDE_A_FRAME: Final = frozenset(
    (
        FrameErrorKind.COBS,
        FrameErrorKind.TOO_SHORT,
        FrameErrorKind.CRC_MISMATCH,
        FrameErrorKind.OVERSIZE,
    )
)


class Engine:
    """The host side of the board link, driven by bytes and time.

    Args:
        settings: timing and per-sensor settings.
        epoch_offset: added to ``now`` to fill ``SensorRequest.time`` (µs
            since the Unix epoch); the board ignores the value (§1.1), so the
            default of 0 only matters for logs on the board side.
        max_frame_size: bound of the frame decoder.
    """

    def __init__(
        self,
        settings: EngineSettings | None = None,
        *,
        epoch_offset: float = 0.0,
        max_frame_size: int = 1024,
    ) -> None:
        self.settings = settings if settings is not None else EngineSettings()
        self._decoder = FrameDecoder(max_frame_size)
        self._host = HostModel()
        self._host_machine = host_machine(self._host)
        # None until the first state change: the age of the initial IDLE is
        # unknown (the engine is never told the time before its first input).
        self._state_since: float | None = None
        self._events: list[Event] = []
        emit = self._events.append
        records: dict[SensorKey, SensorRecord] = {}
        self._counters = Counters()
        self._clock = BoardClock(self.settings.reset_tolerance)
        self._session = BoardSession()
        self._scheduler = SendScheduler(self.settings, records, self._counters, emit, epoch_offset)
        self._discovery = Discovery(self.settings, self._scheduler)
        self._sensors = Sensors(
            self.settings,
            records=records,
            emit=emit,
            scheduler=self._scheduler,
            session=self._session,
            clock=self._clock,
            counters=self._counters,
        )
        self._records = records
        #: What each kind of request changes once it has left (the scheduler's table).
        self._sent: dict[Request, Callable[[Outgoing, float], None]] = {
            Request.STOP: self._command_sent,
            Request.METADATA: self._metadata_sent,
            Request.CFG: self._cfg_sent,
            Request.COMMAND: self._command_sent,
        }
        self._board_version: int | None = None
        self._last_reset_at = -math.inf
        self._connected_at: float | None = None

    # ------------------------------------------------------------------ views

    @property
    def host_state(self) -> HostState:
        return self._host.state

    @property
    def board_version(self) -> int | None:
        """``payload_board_version`` from the latest announcement, if any."""
        return self._board_version

    def sensor_state(self, key: SensorKey) -> SensorState | None:
        """The state of one sensor, or None if it was never announced."""
        sensor = self._records.get(key)
        return sensor.state if sensor is not None else None

    @property
    def sensor_keys(self) -> tuple[SensorKey, ...]:
        return tuple(sorted(self._records))

    def next_deadline(self) -> float | None:
        """The earliest time at which :meth:`tick` has something to do."""
        if self._host.state in (H.IDLE, H.BOOTLOADER):
            return None
        return earliest(chain(self._link_timers(), self._send_timers()))

    def health(self, now: float) -> EngineHealth:
        """A snapshot of the link and every sensor."""
        return self._counters.snapshot(
            now,
            host_state=self._host.state,
            state_age=now - self._state_since if self._state_since is not None else 0.0,
            board_version=self._board_version,
            decoder=self._decoder.stats(),
            last_frame_at=self._clock.last_frame_at,
            commands_queued=self._scheduler.commands_queued,
            sensors=(self._records[key] for key in sorted(self._records)),
        )

    # ------------------------------------------------------------------ inputs

    def connection_made(self, now: float) -> list[Event]:
        """The port is open. Starts discovery: a metadata request goes out at once."""
        self._counters.connections += 1
        self._connected_at = now
        self._decoder.reset()
        self._clock.port_opened()
        self._session.begin(rebooted=False)
        self._host_fire("connect", now, "port open")
        if self._host.state is H.DISCOVERY:
            self._discovery.start(now)
        return self._input(now)

    def connection_lost(self, now: float, *, reason: str = "port lost") -> list[Event]:
        """The port closed or vanished. Everything becomes unknown.

        ``reason`` goes into the state events: ``"port lost"`` for an unplug,
        e.g. ``"closed by host"`` when the host closed the port itself.
        """
        self._host_fire("disconnect", now, reason)
        self._sensors.lose_all(now, reason)
        self._scheduler.clear()
        self._decoder.reset()
        self._scheduler.out.clear()
        return self._drain()

    def receive_data(self, data: bytes, now: float) -> list[Event]:
        """Bytes read from the port (any chunking), at ``now``."""
        if self._host.state is H.IDLE:
            raise ProtocolStateError("host", self._host.state, "receive_data")
        self._clock.bytes_read(len(data), now)
        bootloader = self._host.state is H.BOOTLOADER
        for item in self._decoder.feed(data):
            if bootloader:
                continue  # the ROM bootloader does not speak this protocol; count only
            if isinstance(item, Frame):
                msg = decode_sensor_data(item.payload)
                if isinstance(msg, MessageError):
                    self._message_error(msg, now)
                else:
                    self._on_data(msg, now)
            else:
                if item.kind in _MAY_HIDE_A_FRAME:
                    self._discovery.frame_lost()
                self._events.append(FrameRejected(now, item))
        # A read this large may have left bytes behind: the backlog goes on.
        return self._input(now, drained=len(data) < FULL_READ)

    def tick(self, now: float) -> list[Event]:
        """Run the timers due at ``now`` and the send scheduler."""
        return self._input(now)

    def data_to_send(self) -> bytes:
        """Bytes to write to the port now (at most one frame), and forget them."""
        out = bytes(self._scheduler.out)
        self._scheduler.out.clear()
        return out

    # ------------------------------------------------------------------ commands

    def request_metadata(self) -> None:
        """Ask the board to announce its sensors again (sent first, paced)."""
        self._require_talking("request_metadata")
        self._scheduler.want_metadata = True

    def note_request(self, req: SensorRequest, now: float) -> None:
        """A request that reached the board at ``now`` without this engine sending it.

        For a replay that starts mid-session (a rotated capture file whose
        predecessors are gone, specs/capture.md §4.1): the board answers the
        live engine's requests, which this engine never made. A metadata
        request or a calibration command opens the solicit window as if sent
        here, so its answer is not taken for a board reset. Changes nothing else.
        """
        if req.request_metadata or req.HasField("calibration_type"):
            self._discovery.note_solicited(now)

    def calibrate(self, calibration_type: int, value: float | None = None) -> None:
        """Queue a calibration request (CalibrationType numbering C, §1.1, §4.8).

        START_x stops every other sensor on the board until STOP_CALIBRATION,
        which sets every sensor to 10 Hz; the engine then re-sends every cfg.
        The board answers each calibration command with a metadata burst whose
        ``calibration.confirmation`` is reported as :class:`SensorAnnounced`.

        Raises:
            CommandRefused: no board, the board's firmware version is unknown
                or older than 4 (other numberings run the wrong calibration,
                §6.2 #11), an unknown type, a non-finite value, or a full queue.
        """
        name = enum_name(CalibrationType, calibration_type, "calibration_type")
        self._require_command_version(name)
        self._scheduler.queue_command(calibration_request(name, calibration_type, value))

    def compensate(self, compensation_type: int, value: float) -> None:
        """Queue a compensation request (§4.8). The board sends no reply.

        Raises:
            CommandRefused: as :meth:`calibrate`, and for a negative value (the
                board casts value x 100 to an unsigned register, §4.8).
        """
        name = enum_name(CompensationType, compensation_type, "compensation_type")
        self._require_command_version(name)
        self._scheduler.queue_command(compensation_request(name, compensation_type, value))

    def enter_bootloader(self, confirm: str) -> None:
        """Send ENTER_BOOTLOADER_MODE. This ERASES the board's application (§4.9).

        The board then stays in its ROM bootloader, across resets, until it is
        re-flashed; the engine sends nothing more, ever.

        Args:
            confirm: must be :data:`BOOTLOADER_CONFIRMATION`.

        Raises:
            CommandRefused: without the confirmation, or with no board connected.
        """
        cmd = bootloader_request(confirm)
        self._require_talking("enter_bootloader")
        self._scheduler.command_first(cmd)

    def _require_talking(self, what: str) -> None:
        if self._host.state in (H.IDLE, H.BOOTLOADER):
            raise CommandRefused(f"{what}: not allowed in host state {self._host.state.value}")

    def _require_command_version(self, what: str) -> None:
        self._require_talking(what)
        check_version(self._board_version, what)

    # ------------------------------------------------------------------ what the board says

    def _message_error(self, err: MessageError, now: float) -> None:
        self._counters.message_errors[err.kind.value] += 1
        if err.kind is MessageErrorKind.UNKNOWN_SENSOR:
            # A whole, valid announcement of a type this schema lacks: asking
            # again would only bring it again (not a lost announcement).
            self._counters.unknown_sensors += 1
            self._events.append(UnknownSensor(now, err.value, err.detail))
        else:
            self._discovery.frame_lost()  # it may have been an announcement
            self._events.append(FrameRejected(now, err))

    def _on_data(self, msg: SensorData, now: float) -> None:
        """Take one valid message: the tick, unknown fields, then its payload."""
        tick = msg.time & 0xFFFF_FFFF
        reset = self._clock.frame(tick, now)
        if reset is not None:
            cause, last_tick = reset
            self._board_reset(now, cause, last_tick, tick)
        field = msg.WhichOneof("data")
        self._check_unknown_fields(msg, field)
        if field is None:
            # Only `time`: a payload under a tag this schema lacks (counted by tag above).
            # A board left calibrating streams only its target, an Atlas chip
            # on a known tag: this one streams (§4.12).
            self._session.streams_unknown = True
            self._counters.unknown_sensors += 1
            self._events.append(UnknownSensor(now, None, "SensorData with no known payload"))
            return
        if field == "metadata":
            self._on_metadata(msg.metadata, tick, now)
            return
        self._on_sample(sample_key(msg, field), msg, tick, now)

    def _check_unknown_fields(self, msg: SensorData, field: str | None) -> None:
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

    def _on_metadata(self, md: Metadata, tick: int, now: float) -> None:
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
            self._board_version = info.payload_board_version
        sensor = self._records.get(key)
        # It may have waited in the host as long as its gap (BoardClock).
        solicited = now - self._clock.host_gap <= self._discovery.solicited_until
        if (
            sensor is not None
            and sensor.state is not S.LOST
            and not solicited
            and now - self._last_reset_at > self.settings.solicit_window
        ):
            self._board_reset(now, ResetCause.UNSOLICITED_METADATA, self._clock.max_tick, tick)
        repeated = sensor is not None and sensor.state is not S.LOST
        if sensor is None:
            settings = self.settings.for_sensor(key)
            if (
                (self._session.host_calibrated or self._session.board_calibrated)
                and settings.required
                and key not in self.settings.sensors  # a table of its own: as it says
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

    def _on_sample(self, key: SensorKey, msg: SensorData, tick: int, now: float) -> None:
        sensor = self._records.get(key)
        if sensor is not None:
            self._sensors.sample(sensor, msg, tick, now)
            return
        if not self.settings.for_sensor(key).enabled:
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
        self._events.append(Sample(now, key, tick, msg, None))

    def _board_reset(
        self, now: float, cause: ResetCause, last_tick: int | None, new_tick: int
    ) -> None:
        self._counters.resets += 1
        self._last_reset_at = now
        self._events.append(BoardReset(now, cause, last_tick, new_tick))
        _log.warning("board_reset", cause=cause.value, last_tick=last_tick, new_tick=new_tick)
        self._scheduler.clear_commands()  # calibration steps are meaningless after a reset
        session = self._session
        session.begin(rebooted=True)
        if session.start_sent_at is not None and now - session.start_sent_at <= (
            self.settings.solicit_window
        ):
            # A START_x left around the reset: the rebooted board may have
            # processed it and stopped every other sensor, ignoring our cfgs
            # until a STOP. Send one first, so that the board's state is known.
            self._scheduler.stop_reason = "after a reset"
        session.start_sent_at = None
        self._sensors.reconfigure_all(now, f"board reset ({cause.value})", None)
        self._host_fire("board_reset", now, f"board reset ({cause.value})")
        # Ask what the rebooted board has (sensors may have failed or
        # recovered), once the cfgs that restart the data have left.
        self._scheduler.want_refresh = True

    # ------------------------------------------------------------------ timers

    def _input(self, now: float, *, drained: bool = True) -> list[Event]:
        self._clock.input_done(now, drained=drained)
        if self._host.state in (H.IDLE, H.BOOTLOADER):
            return self._drain()
        if self._host.state is not H.DISCOVERY and self._discovery.next_refresh_at is None:
            # Discovery can end without its quiet period (a START_x sent while
            # discovering goes straight to CALIBRATING): the refresh, which
            # finds a sensor whose announcement was lost, must run all the same.
            self._discovery.schedule_refresh(now)
        run_due(self._link_timers(), now)
        self._evaluate_host(now)
        run_due(self._send_timers(), now)
        return self._drain()

    def _link_timers(self) -> Iterator[Timer]:
        """Every timer but the send slot's, in the order they run; see :mod:`.timers`.

        ==================  =============================================  ==============
        timer               due                                            action
        ==================  =============================================  ==============
        discovery quiet     last announcement + ``discovery_quiet``        discovered
        discovery ask       the backoff's next ask (nothing announced)     ask again
        metadata refresh    ``metadata_refresh_interval`` after the last   ask (after cfgs)
        discovery recheck   a repeat's answer + ``solicit_window``         check again
        sensor stale        last sample + ``stale_timeout``                stale, cfg again
        cfg unanswered      cfg sent + its backoff                         cfg again, give up
        slow retry          FAILED + ``failed_retry_interval``             one more cfg
        silence             last valid frame + ``silence_timeout``         lose all, discover
        ==================  =============================================  ==============
        """
        discovery = self._discovery
        if self._host.state is H.DISCOVERY:
            if discovery.last_announce_at is not None:
                due = discovery.last_announce_at + self.settings.discovery_quiet
                yield Timer(due, self._discovered)
            elif discovery.next_ask_at is not None:
                yield Timer(discovery.next_ask_at, discovery.ask_again)
        else:
            if discovery.next_refresh_at is not None:
                yield Timer(discovery.next_refresh_at, discovery.refresh)
            if discovery.recheck_at is not None:
                yield Timer(discovery.recheck_at, self._recheck)
        yield from self._sensors.timers(calibrating=self._host.state is H.CALIBRATING)
        # Only a board that was streaming can fall silent: while sensors are
        # merely configuring, their own cfg timeouts decide (and a sensor that
        # never answers must end FAILED, not loop through re-discovery).
        if self._host.state is not H.DISCOVERY and self._sensors.expecting_data():
            base = self._clock.last_frame_at
            if base is None:
                base = self._connected_at
            if base is not None:
                yield Timer(base + self.settings.silence_timeout, partial(self._silence, base))

    def _send_timers(self) -> Iterator[Timer]:
        """The send slot: due once the board's pacing allows, if a request waits."""
        due = self._scheduler.due()
        if due is not None:
            yield Timer(due, self._send_next)

    def _discovered(self, now: float) -> None:
        self._host_fire("discovered", now, f"{self._discovery.heard} sensor(s) announced")
        self._discovery.ended(now, self._expected())

    def _recheck(self, now: float) -> None:
        self._discovery.check(self._expected())

    def _expected(self) -> set[SensorKey]:
        """Sensors a discovery should have heard: known and LOST, or enabled in the settings."""
        return self._sensors.lost() | {k for k, v in self.settings.sensors.items() if v.enabled}

    def _silence(self, base: float, now: float) -> None:
        self._host_fire("silence", now, f"no valid frame for {now - base:.1f} s")
        self._sensors.lose_all(now, "board silent")
        self._scheduler.clear()
        self._discovery.start(now)

    def _evaluate_host(self, now: float) -> None:
        state = self._host.state
        if state not in (H.CONFIGURING, H.STREAMING):
            return
        # SILENT (announced, no data: optional) holds nothing up, as FAILED does not.
        active = [s for s in self._records.values() if s.state not in _S_SETTLED]
        all_streaming = bool(active) and all(s.state is S.STREAMING for s in active)
        if state is H.CONFIGURING and all_streaming:
            self._host_fire("all_streaming", now, f"{len(active)} sensor(s) streaming")
        elif state is H.STREAMING and not all_streaming:
            waiting = ", ".join(str(s.key) for s in active if s.state is not S.STREAMING)
            self._host_fire("degraded", now, f"not streaming: {waiting}")

    # ------------------------------------------------------------------ sending

    def _send_next(self, now: float) -> None:
        if self._scheduler.out:
            return  # the last frame has not been taken yet (data_to_send)
        while (item := self._scheduler.pop_next()) is not None:
            if self._scheduler.send(item, now):
                self._sent[item.kind](item, now)
                return

    def _metadata_sent(self, item: Outgoing, now: float) -> None:
        self._discovery.metadata_sent(now, discovering=self._host.state is H.DISCOVERY)

    def _cfg_sent(self, item: Outgoing, now: float) -> None:
        sensor = item.sensor
        assert sensor is not None
        sensor.cfg_attempts += 1
        sensor.cfgs_sent += 1
        sensor.cfg_sent_at = now
        sensor.period_ms = sensor.settings.period_ms
        if sensor.state in (S.ANNOUNCED, S.FAILED):
            self._sensors.fire(sensor, "send_cfg", now, "cfg sent")

    def _command_sent(self, item: Outgoing, now: float) -> None:
        req = item.request
        if req.HasField("mcu_command"):
            self._host_fire("enter_bootloader", now, "ENTER_BOOTLOADER_MODE sent")
            self._scheduler.clear()
            return
        if not req.HasField("calibration_type"):
            return
        ctype = req.calibration_type
        # From now on the board announces NONE and every entry (§4.11).
        self._session.host_calibrated = True
        # Every calibration command is answered by a full metadata burst.
        self._discovery.solicit(now)
        target = START_TARGETS.get(ctype)
        # No cfg waits here to be cancelled: a command leaves only when no cfg
        # does (the scheduler's order).
        self._session.start_sent_at = now if target is not None else None
        name = CalibrationType.Name(ctype)
        if target is not None:
            self._host_fire("start_calibration", now, name)
            self._sensors.calibration_started(target, name, now)
        elif ctype == STOP:
            self._host_fire("stop_calibration", now, "STOP_CALIBRATION sent")
            self._sensors.reconfigure_all(
                now, "STOP_CALIBRATION reset every rate to 10 Hz", _BOARD_DEFAULT_PERIOD_MS
            )

    # ------------------------------------------------------------------ host machine

    def _host_fire(self, trigger: str, now: float, reason: str) -> None:
        old = self._host.state
        if fire(self._host_machine, "host", self._host, trigger):
            self._state_since = now
            self._events.append(HostStateChanged(now, old, self._host.state, reason))
            _log.info("host_state", old=old.value, new=self._host.state.value, reason=reason)

    def _drain(self) -> list[Event]:
        events = self._events.copy()
        self._events.clear()
        return events
