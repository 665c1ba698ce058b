"""The engine: the parts of the host side of the link, composed. Sans-I/O.

Bytes and time go in, events and bytes come out; the engine does no I/O and reads no clock::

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
changes only by their triggers: the host's in :class:`.host.Host`, each
sensor's in :class:`.sensors.Sensors`. The parts decide when a trigger fires;
this module holds the one list of timers (:meth:`Engine._link_timers`).
Recovery rules and timing constants are in ``specs/protocol.md``.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import partial
from itertools import chain
from typing import Final

from jaiabot_sensors.events import Event, FrameRejected, HostState, SensorState
from jaiabot_sensors.machines import ProtocolStateError
from jaiabot_sensors.messages import CalibrationType, CompensationType, SensorRequest
from jaiabot_sensors.settings import EngineSettings, SensorKey
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    FrameErrorKind,
    MessageError,
    decode_sensor_data,
)

from .clock import FULL_READ, BoardClock
from .commands import (
    bootloader_request,
    calibration_request,
    check_version,
    compensation_request,
    enum_name,
)
from .discovery import Discovery
from .health import Counters, EngineHealth
from .host import Host
from .intake import Intake
from .scheduler import SendScheduler
from .sensor_record import SensorRecord
from .sensors import Sensors
from .sent import AfterSend
from .session import BoardSession
from .timers import Timer, earliest, run_due

__all__ = ["Engine"]

H = HostState
S = SensorState

#: States that need nothing more from the host for it to be STREAMING.
_S_SETTLED = (S.DISABLED, S.FAILED, S.LOST, S.SILENT)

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
        self._events: list[Event] = []
        emit = self._events.append
        self._host = Host(emit)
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
        self._intake = Intake(
            self.settings,
            emit=emit,
            host=self._host,
            records=records,
            sensors=self._sensors,
            discovery=self._discovery,
            scheduler=self._scheduler,
            clock=self._clock,
            session=self._session,
            counters=self._counters,
        )
        self._after_send = AfterSend(
            host=self._host,
            sensors=self._sensors,
            discovery=self._discovery,
            scheduler=self._scheduler,
            session=self._session,
        )

    # ------------------------------------------------------------------ views

    @property
    def host_state(self) -> HostState:
        return self._host.state

    @property
    def board_version(self) -> int | None:
        """``payload_board_version`` from the latest announcement, if any."""
        return self._intake.board_version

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
            state_age=now - self._host.since if self._host.since is not None else 0.0,
            board_version=self._intake.board_version,
            decoder=self._decoder.stats(),
            last_frame_at=self._clock.last_frame_at,
            commands_queued=self._scheduler.commands_queued,
            sensors=(self._records[key] for key in sorted(self._records)),
        )

    # ------------------------------------------------------------------ inputs

    def connection_made(self, now: float) -> list[Event]:
        """The port is open. Starts discovery: a metadata request goes out at once."""
        self._counters.connections += 1
        self._decoder.reset()
        self._clock.port_opened(now)
        self._session.begin(rebooted=False)
        self._host.fire("connect", now, "port open")
        if self._host.state is H.DISCOVERY:
            self._discovery.start(now)
        return self._input(now)

    def connection_lost(self, now: float, *, reason: str = "port lost") -> list[Event]:
        """The port closed or vanished. Everything becomes unknown.

        ``reason`` goes into the state events: ``"port lost"`` for an unplug,
        e.g. ``"closed by host"`` when the host closed the port itself.
        """
        self._host.fire("disconnect", now, reason)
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
                    self._intake.message_error(msg, now)
                else:
                    self._intake.message(msg, now)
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
        self._host.require_talking("request_metadata")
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
        self._host.require_talking("enter_bootloader")
        self._scheduler.command_first(cmd)

    def _require_command_version(self, what: str) -> None:
        self._host.require_talking(what)
        check_version(self._intake.board_version, what)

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
            base = self._clock.heard_since()
            if base is not None:
                yield Timer(base + self.settings.silence_timeout, partial(self._silence, base))

    def _send_timers(self) -> Iterator[Timer]:
        """The send slot: due once the board's pacing allows, if a request waits."""
        due = self._scheduler.due()
        if due is not None:
            yield Timer(due, self._send_next)

    def _discovered(self, now: float) -> None:
        self._host.fire("discovered", now, f"{self._discovery.heard} sensor(s) announced")
        self._discovery.ended(now, self._expected())

    def _recheck(self, now: float) -> None:
        self._discovery.check(self._expected())

    def _expected(self) -> set[SensorKey]:
        """Sensors a discovery should have heard: known and LOST, or enabled in the settings."""
        return self._sensors.lost() | {k for k, v in self.settings.sensors.items() if v.enabled}

    def _silence(self, base: float, now: float) -> None:
        self._host.fire("silence", now, f"no valid frame for {now - base:.1f} s")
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
            self._host.fire("all_streaming", now, f"{len(active)} sensor(s) streaming")
        elif state is H.STREAMING and not all_streaming:
            waiting = ", ".join(str(s.key) for s in active if s.state is not S.STREAMING)
            self._host.fire("degraded", now, f"not streaming: {waiting}")

    # ------------------------------------------------------------------ sending

    def _send_next(self, now: float) -> None:
        if self._scheduler.out:
            return  # the last frame has not been taken yet (data_to_send)
        while (item := self._scheduler.pop_next()) is not None:
            if self._scheduler.send(item, now):
                self._after_send(item, now)
                return

    def _drain(self) -> list[Event]:
        events = self._events.copy()
        self._events.clear()
        return events
