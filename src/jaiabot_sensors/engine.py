"""The protocol engine: discovery, configuration, streaming and recovery. Sans-I/O.

Bytes and time go in, events and bytes come out; the engine does no I/O and reads no clock::

    engine = Engine(settings)
    events = engine.connection_made(now)
    events += engine.receive_data(chunk, now)    # whatever the port returned
    events += engine.tick(now)                    # timers; call by next_deadline()
    port.write(engine.data_to_send())             # at most one frame per ~1.1 s

The engine never reads a clock, never sleeps, never touches a port. Every
input method runs the timers due at ``now`` and the send scheduler, so the
caller only has to call :meth:`tick` when nothing else happens before
:meth:`next_deadline`.

The two state tables live in :mod:`jaiabot_sensors.machines`; this module
decides when their triggers fire. Recovery rules and timing constants are in
``specs/protocol.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import Final

from google.protobuf.unknown_fields import UnknownFieldSet

from jaiabot_sensors import catalog
from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import (
    BoardReset,
    CommandSent,
    Event,
    FrameRejected,
    HostState,
    HostStateChanged,
    ResetCause,
    Sample,
    SensorAnnounced,
    SensorInfo,
    SensorState,
    SensorStateChanged,
    UnknownSensor,
    command_of,
)
from jaiabot_sensors.machines import (
    HostModel,
    ProtocolStateError,
    SensorModel,
    fire,
    host_machine,
    sensor_machine,
)
from jaiabot_sensors.messages import (
    CalibrationType,
    CompensationType,
    Configuration,
    Metadata,
    Sensor,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.settings import (
    C_FLUOR,
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)
from jaiabot_sensors.wire import (
    EncodeError,
    Frame,
    FrameDecoder,
    FrameErrorKind,
    MessageError,
    MessageErrorKind,
    decode_sensor_data,
    encode_request,
)

__all__ = [
    "BOOTLOADER_CONFIRMATION",
    "CommandRefused",
    "Engine",
    "EngineHealth",
    "SensorHealth",
]

_log = get_logger("jaiabot_sensors.engine")

#: What :meth:`Engine.enter_bootloader` must be given: the command erases the
#: board's application (§4.9), so it is never sent by accident.
BOOTLOADER_CONFIRMATION: Final = "erase-application"

#: Firmware versions that use CalibrationType numbering C and know CompensationType.
_MIN_COMMAND_VERSION = 4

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
_CALIBRATION_PERIOD_MS = 1000  # START_x puts the target at 1 Hz (§4.8)
_BOARD_DEFAULT_PERIOD_MS = 100  # STOP_CALIBRATION puts every sensor at 10 Hz (§4.8)

_CT = CalibrationType
_START_TARGETS: Final[dict[int, int]] = {
    _CT.Value("START_EC_CALIBRATION"): Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"),
    _CT.Value("START_DO_CALIBRATION"): Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"),
    _CT.Value("START_PH_CALIBRATION"): Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"),
}
_STOP = _CT.Value("STOP_CALIBRATION")

H = HostState
S = SensorState

#: States that need nothing more from the host for it to be STREAMING.
_S_SETTLED = (S.DISABLED, S.FAILED, S.LOST, S.SILENT)

#: Sensor NONE (1): announced by the firmware in every burst after a
#: calibration command and never streamed (§4.11, §4.12); counted, nothing more.
_NONE = Sensor.Value("NONE")
_TSYS01 = Sensor.Value("TSYS01__SENSOR")

#: Frame errors that may have been a lost announcement (discovery asks again):
#: not an empty frame (two delimiters) nor the text before a recovered frame.
_MAY_HIDE_A_FRAME = frozenset(
    (
        FrameErrorKind.COBS,
        FrameErrorKind.TOO_SHORT,
        FrameErrorKind.CRC_MISMATCH,
        FrameErrorKind.OVERSIZE,
    )
)

#: Tick deltas kept per sensor to estimate the period the board really runs.
_RATE_WINDOW = 7


class CommandRefused(RuntimeError):
    """A command the engine will not send, and why (local misuse, not corruption)."""


class _Sensor(SensorModel):
    """The engine's record of one (sensor, instance)."""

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

    def restart_rate(self) -> None:
        """The board's period changes (a cfg, a calibration, a reset): measure afresh."""
        self.last_tick = None
        self.deltas.clear()
        self.ewma_period_ms = None

    def response_timeout(self) -> float:
        # Exponential backoff on unanswered cfgs: 3, 6, 12, ... s by default.
        return self.settings.first_sample_timeout * 2.0 ** max(0, self.cfg_attempts - 1)


@dataclass(frozen=True, slots=True)
class SensorHealth:
    """One (sensor, instance) in a health snapshot."""

    key: SensorKey
    state: SensorState
    enabled: bool
    configured_rate: float
    #: The rate the board was last told to run (the configured one, 1 Hz for
    #: a calibration's target, 10 Hz after STOP_CALIBRATION until our cfg).
    expected_rate: float
    #: From the board's ticks, at the rate it really delivers (None unless STREAMING).
    achieved_rate: float | None
    last_sample_age: float | None
    samples: int
    samples_lost: int
    cfgs_sent: int
    init_failed: bool
    firmware_version: int | None
    calibration_confirmation: int | None
    required: bool = True
    #: Longest interval between two samples (s), the gaps of unplugs, stale
    #: spells and resets included (specs/protocol.md §4, "Rate and loss");
    #: None before two samples.
    longest_gap: float | None = None


@dataclass(frozen=True, slots=True)
class EngineHealth:
    """The link and every sensor, as the engine sees them at ``now``."""

    now: float
    host_state: HostState
    state_age: float
    connected: bool
    board_version: int | None
    frames_ok: int
    frames_recovered: int
    frame_errors: dict[str, int]
    message_errors: dict[str, int]
    bytes_in: int
    bytes_dropped: int
    last_frame_age: float | None
    resets: int
    connections: int
    requests_sent: int
    commands_queued: int
    unannounced_samples: int
    disabled_samples: int
    unknown_sensors: int
    sensors: tuple[SensorHealth, ...]
    #: Announcements of sensor NONE (1), ignored (§4.11).
    none_announcements: int = 0
    #: Fields of a valid SensorData this schema does not know, by tag: ``"19"``
    #: for a top-level one (a payload under a tag the host lacks, §4.12),
    #: ``"oem_ec.9"`` for one inside a known payload.
    unknown_fields: dict[str, int] = dataclasses.field(default_factory=dict)
    #: STOP_CALIBRATIONs the engine sent itself to end a calibration an
    #: earlier session left running (§4.2, §6.2 #19).
    calibrations_ended: int = 0
    #: Samples under a ``SensorData`` payload field that no sensor type of
    #: the catalog claims, by field (also counted in ``unknown_sensors``).
    uncatalogued_payloads: dict[str, int] = dataclasses.field(default_factory=dict)

    @property
    def frame_errors_total(self) -> int:
        return sum(n for k, n in self.frame_errors.items() if k != FrameErrorKind.EMPTY.value)


@dataclass(slots=True)
class _Command:
    request: SensorRequest
    what: str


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
        self._epoch_offset = epoch_offset
        self._decoder = FrameDecoder(max_frame_size)
        self._host = HostModel()
        self._host_machine = host_machine(self._host)
        self._sensor_machine = sensor_machine()
        self._sensors: dict[SensorKey, _Sensor] = {}
        self._events: list[Event] = []
        self._out = bytearray()
        # None until the first state change: the age of the initial IDLE is
        # unknown (the engine is never told the time before its first input).
        self._state_since: float | None = None
        # scheduler
        self._want_metadata = False
        # A metadata request that may wait for the cfgs (periodic refresh, after
        # a reset): data resumes first, the new sensor set is learnt after.
        self._want_refresh = False
        # Why a STOP_CALIBRATION must go before anything else (see
        # _board_reset and _board_left_calibrating); None if none must.
        self._stop_reason: str | None = None
        self._start_sent_at: float | None = None
        self._cfg_queue: OrderedDict[SensorKey, None] = OrderedDict()
        self._commands: deque[_Command] = deque()
        self._last_send: float = -math.inf
        # discovery
        self._discovery_interval = self.settings.discovery_backoff[0]
        self._next_discovery_at: float | None = None
        self._last_announce_at: float | None = None
        self._next_refresh_at: float | None = None
        self._solicited_until = -math.inf
        # Keys announced since the current discovery began, frame errors seen
        # then, and the metadata requests it may still repeat (specs/protocol.md §4).
        self._heard: set[SensorKey] = set()
        self._heard_before: set[SensorKey] = set()
        self._discovery_errors = 0
        self._discovery_retries_left = 0
        # A repeated request waits to be sent, then its answer for solicit_window.
        self._recheck_pending = False
        self._recheck_at: float | None = None
        # board session (since the port opened or the board reset): did a
        # calibration command leave (ours), did the board announce NONE
        # (someone's, §4.11).
        self._host_calibrated = False
        self._board_calibrated = False
        self._board_rebooted = False
        # and did data come under a tag this schema lacks (the board streams).
        self._board_streams_unknown = False
        # board
        self._board_version: int | None = None
        self._boot_est: float | None = None
        self._wraps = 0
        self._max_tick: int | None = None
        self._last_reset_at = -math.inf
        self._last_frame_at: float | None = None
        self._connected_at: float | None = None
        # The last input after which nothing was left waiting in the host (a
        # tick, or bytes fewer than FULL_READ), and how long before this input
        # it was: the bytes given now may have waited in the host that long (a
        # host paused or not scheduled, a backlog read in several pieces, not
        # a board that restarted).
        self._drained_at: float | None = None
        self._host_gap = 0.0
        # counters
        self._message_errors = dict.fromkeys((k.value for k in MessageErrorKind), 0)
        self._resets = 0
        self._connections = 0
        self._requests_sent = 0
        self._unannounced = 0
        self._disabled_samples = 0
        self._unknown_sensors = 0
        self._uncatalogued_payloads: dict[str, int] = {}
        self._none_announcements = 0
        self._unknown_fields: dict[str, int] = {}
        self._calibrations_ended = 0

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
        sensor = self._sensors.get(key)
        return sensor.state if sensor is not None else None

    @property
    def sensor_keys(self) -> tuple[SensorKey, ...]:
        return tuple(sorted(self._sensors))

    def next_deadline(self) -> float | None:
        """The earliest time at which :meth:`tick` has something to do."""
        if self._host.state in (H.IDLE, H.BOOTLOADER):
            return None
        candidates: list[float] = []
        if self._has_work():
            candidates.append(self._last_send + self.settings.min_send_interval)
        if self._host.state is H.DISCOVERY:
            if self._last_announce_at is not None:
                candidates.append(self._last_announce_at + self.settings.discovery_quiet)
            elif self._next_discovery_at is not None:
                candidates.append(self._next_discovery_at)
        if self._next_refresh_at is not None:
            candidates.append(self._next_refresh_at)
        if self._recheck_at is not None and self._host.state is not H.DISCOVERY:
            candidates.append(self._recheck_at)
        expecting = False
        for s in self._sensors.values():
            t = self._sensor_deadline(s)
            if t is not None:
                candidates.append(t)
            expecting = expecting or s.state in (S.STREAMING, S.STALE)
        if expecting and self._host.state is not H.DISCOVERY:
            base = self._last_frame_at if self._last_frame_at is not None else self._connected_at
            if base is not None:
                candidates.append(base + self.settings.silence_timeout)
        return min(candidates) if candidates else None

    def health(self, now: float) -> EngineHealth:
        """A snapshot of the link and every sensor."""
        stats = self._decoder.stats()
        sensors = []
        for key in sorted(self._sensors):
            s = self._sensors[key]
            info = s.info
            sensors.append(
                SensorHealth(
                    key=key,
                    state=s.state,
                    enabled=s.settings.enabled,
                    configured_rate=float(s.settings.sample_rate),
                    expected_rate=1000.0 / s.period_ms,
                    achieved_rate=(
                        1000.0 / s.ewma_period_ms
                        if s.ewma_period_ms and s.state is S.STREAMING
                        else None
                    ),
                    last_sample_age=(
                        now - s.last_sample_at if s.last_sample_at is not None else None
                    ),
                    samples=s.samples,
                    samples_lost=s.samples_lost,
                    cfgs_sent=s.cfgs_sent,
                    init_failed=s.init_failed,
                    firmware_version=info.payload_board_version,
                    calibration_confirmation=info.calibration_confirmation,
                    required=s.settings.required,
                    longest_gap=(
                        s.longest_gap_ms / 1000.0 if s.longest_gap_ms is not None else None
                    ),
                )
            )
        return EngineHealth(
            now=now,
            host_state=self._host.state,
            state_age=now - self._state_since if self._state_since is not None else 0.0,
            connected=self._host.state is not H.IDLE,
            board_version=self._board_version,
            frames_ok=stats.frames,
            frames_recovered=stats.recovered,
            frame_errors={k.value: n for k, n in stats.errors.items()},
            message_errors=dict(self._message_errors),
            bytes_in=stats.bytes_in,
            bytes_dropped=stats.bytes_dropped,
            last_frame_age=now - self._last_frame_at if self._last_frame_at is not None else None,
            resets=self._resets,
            connections=self._connections,
            requests_sent=self._requests_sent,
            commands_queued=len(self._commands),
            unannounced_samples=self._unannounced,
            disabled_samples=self._disabled_samples,
            unknown_sensors=self._unknown_sensors,
            uncatalogued_payloads=dict(self._uncatalogued_payloads),
            sensors=tuple(sensors),
            none_announcements=self._none_announcements,
            unknown_fields=dict(self._unknown_fields),
            calibrations_ended=self._calibrations_ended,
        )

    # ------------------------------------------------------------------ inputs

    def connection_made(self, now: float) -> list[Event]:
        """The port is open. Starts discovery: a metadata request goes out at once."""
        self._connections += 1
        self._connected_at = now
        self._decoder.reset()
        self._boot_est = None
        self._max_tick = None
        self._wraps = 0
        self._last_frame_at = None
        self._new_board_session(rebooted=False)
        self._host_fire("connect", now, "port open")
        if self._host.state is H.DISCOVERY:
            self._start_discovery(now)
        return self._input(now)

    def connection_lost(self, now: float, *, reason: str = "port lost") -> list[Event]:
        """The port closed or vanished. Everything becomes unknown.

        ``reason`` goes into the state events: ``"port lost"`` for an unplug,
        e.g. ``"closed by host"`` when the host closed the port itself.
        """
        self._host_fire("disconnect", now, reason)
        self._lose_all(now, reason)
        self._clear_schedule()
        self._decoder.reset()
        self._out.clear()
        return self._drain()

    def receive_data(self, data: bytes, now: float) -> list[Event]:
        """Bytes read from the port (any chunking), at ``now``."""
        if self._host.state is H.IDLE:
            raise ProtocolStateError("host", self._host.state, "receive_data")
        last = self._drained_at
        gap = max(0.0, now - last) if last is not None else 0.0
        # How long the oldest of these bytes may have waited in the host: since
        # it last had nothing waiting (a host paused, not scheduled, still
        # reading a backlog), or as long as the line needs to carry them, if longer.
        self._host_gap = max(gap, len(data) / _LINE_BYTES_PER_S)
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
                    self._discovery_errors += 1
                self._events.append(FrameRejected(now, item))
        # A read this large may have left bytes behind: the backlog goes on.
        return self._input(now, drained=len(data) < FULL_READ)

    def tick(self, now: float) -> list[Event]:
        """Run the timers due at ``now`` and the send scheduler."""
        return self._input(now)

    def _input(self, now: float, *, drained: bool = True) -> list[Event]:
        if drained:
            self._drained_at = now
        self._host_gap = 0.0
        return self._run(now)

    def data_to_send(self) -> bytes:
        """Bytes to write to the port now (at most one frame), and forget them."""
        out = bytes(self._out)
        self._out.clear()
        return out

    # ------------------------------------------------------------------ commands

    def request_metadata(self) -> None:
        """Ask the board to announce its sensors again (sent first, paced)."""
        self._require_talking("request_metadata")
        self._want_metadata = True

    def note_request(self, req: SensorRequest, now: float) -> None:
        """A request that reached the board at ``now`` without this engine sending it.

        For a replay that starts mid-session (a rotated capture file whose
        predecessors are gone, specs/capture.md §4.1): the board answers the
        live engine's requests, which this engine never made. A metadata
        request or a calibration command opens the solicit window as if sent
        here, so its answer is not taken for a board reset. Changes nothing else.
        """
        if req.request_metadata or req.HasField("calibration_type"):
            self._solicited_until = max(self._solicited_until, now + self.settings.solicit_window)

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
        name = self._check_enum(CalibrationType, calibration_type, "calibration_type")
        self._require_command_version(name)
        req = SensorRequest(calibration_type=calibration_type)  # type: ignore[arg-type]
        if value is not None:
            if not math.isfinite(value):
                raise CommandRefused(f"{name}: calibration_value must be finite, got {value}")
            req.calibration_value = value
        self._queue_command(req, f"calibration {name}" + (f" {value}" if value is not None else ""))

    def compensate(self, compensation_type: int, value: float) -> None:
        """Queue a compensation request (§4.8). The board sends no reply.

        Raises:
            CommandRefused: as :meth:`calibrate`, and for a negative value (the
                board casts value x 100 to an unsigned register, §4.8).
        """
        name = self._check_enum(CompensationType, compensation_type, "compensation_type")
        self._require_command_version(name)
        if not math.isfinite(value) or value < 0:
            raise CommandRefused(f"{name}: value must be finite and >= 0, got {value}")
        req = SensorRequest(compensation_type=compensation_type)  # type: ignore[arg-type]
        req.compensation_value = value
        self._queue_command(req, f"compensation {name} {value}")

    def enter_bootloader(self, confirm: str) -> None:
        """Send ENTER_BOOTLOADER_MODE. This ERASES the board's application (§4.9).

        The board then stays in its ROM bootloader, across resets, until it is
        re-flashed; the engine sends nothing more, ever.

        Args:
            confirm: must be :data:`BOOTLOADER_CONFIRMATION`.

        Raises:
            CommandRefused: without the confirmation, or with no board connected.
        """
        if confirm != BOOTLOADER_CONFIRMATION:
            raise CommandRefused(
                f"enter_bootloader erases the board's application; pass "
                f"confirm={BOOTLOADER_CONFIRMATION!r} to mean it"
            )
        self._require_talking("enter_bootloader")
        req = SensorRequest(mcu_command="ENTER_BOOTLOADER_MODE")
        # Ahead of everything else: nothing queued behind it would be read.
        self._commands.appendleft(_Command(req, "mcu_command ENTER_BOOTLOADER_MODE"))

    # ------------------------------------------------------------------ internals: data

    def _message_error(self, err: MessageError, now: float) -> None:
        self._message_errors[err.kind.value] += 1
        if err.kind is MessageErrorKind.UNKNOWN_SENSOR:
            # A whole, valid announcement of a type this schema lacks: asking
            # again would only bring it again (not a lost announcement).
            self._unknown_sensors += 1
            self._events.append(UnknownSensor(now, err.value, err.detail))
        else:
            self._discovery_errors += 1  # it may have been an announcement
            self._events.append(FrameRejected(now, err))

    def _on_data(self, msg: SensorData, now: float) -> None:
        """Take one valid message: the tick, unknown fields, then its payload."""
        tick = msg.time & 0xFFFF_FFFF
        self._last_frame_at = now
        self._check_tick(tick, now)
        field = msg.WhichOneof("data")
        self._check_unknown_fields(msg, field)
        if field is None:
            # Only `time`: a payload under a tag this schema lacks (counted by tag above).
            # A board left calibrating streams only its target, an Atlas chip
            # on a known tag: this one streams (§4.12).
            self._board_streams_unknown = True
            self._unknown_sensors += 1
            self._events.append(UnknownSensor(now, None, "SensorData with no known payload"))
            return
        if field == "metadata":
            self._on_metadata(msg.metadata, tick, now)
            return
        key = catalog.key_of_payload(msg, field)
        if key is None:
            # A payload this schema has but no sensor type of the catalog
            # claims: counted by field, never taken for another sensor's.
            count = self._uncatalogued_payloads.get(field, 0)
            self._uncatalogued_payloads[field] = count + 1
            self._unknown_sensors += 1
            self._events.append(
                UnknownSensor(now, None, f"payload {field!r} is in no catalog entry")
            )
            return
        self._on_sample(key, msg, tick, now)

    def _check_unknown_fields(self, msg: SensorData, field: str | None) -> None:
        # A field this schema does not know is kept by protobuf as an unknown
        # field of a valid message (§4.12: e.g. a TSYS01 payload under another
        # tag). Count it by tag and warn once per tag, never drop it silently.
        top = UnknownFieldSet(msg)
        for i in range(len(top)):
            self._unknown_field(str(top[i].field_number))
        if field is not None:
            inner = UnknownFieldSet(getattr(msg, field))
            for i in range(len(inner)):
                self._unknown_field(f"{field}.{inner[i].field_number}")

    def _unknown_field(self, tag: str) -> None:
        count = self._unknown_fields.get(tag, 0)
        if count == 0:
            _log.warning(
                "unknown_field",
                field=tag,
                detail="SensorData carries a field this host does not know; counted, not used",
            )
        self._unknown_fields[tag] = count + 1

    def _check_tick(self, tick: int, now: float) -> None:
        # The board's tick is ms since it booted (§6.2 #10). Each frame gives an
        # estimate of the boot time, now - tick; latency only ever makes it
        # later, so the running minimum is the best estimate. A reset (the tick
        # went back, or started again while we were not looking) moves the
        # estimate later by far more than any latency. A 32-bit wrap moves it
        # by exactly 2**32 ms, which is not a reset.
        est = now - (tick + self._wraps * 2**32) / 1000.0
        if self._boot_est is None:
            self._boot_est = est
            self._max_tick = tick
            return
        jump = est - self._boot_est
        tolerance = self.settings.reset_tolerance
        wrapped = jump > tolerance and abs(jump - _WRAP_S) <= tolerance
        if wrapped:
            self._wraps += 1
            est -= _WRAP_S
            jump -= _WRAP_S
        last = self._max_tick
        # A tick that fell is a reset whatever the host did meanwhile (frames
        # come in order; the Bar30's is 44 ms older than its frame, §4.11).
        fell = not wrapped and last is not None and last - tick > tolerance * 1000
        # A later boot time with a tick that went on is a reset only beyond
        # what the host's own gap explains: bytes read after the host was not
        # running (a SIGSTOP, a suspend, a starved reader) waited that long in
        # its buffer, on top of the latency the tolerance is for
        # (specs/protocol.md §4).
        if fell or jump > tolerance + self._host_gap:
            self._boot_est = est
            self._max_tick = tick
            cause = ResetCause.TICK_BACKWARDS if fell else ResetCause.TICK_RESTARTED
            self._board_reset(now, cause, last, tick)
            return
        self._boot_est = min(self._boot_est, est)
        self._max_tick = tick

    def _on_metadata(self, md: Metadata, tick: int, now: float) -> None:
        if self._host.state is H.DISCOVERY:
            self._last_announce_at = now
        if md.sensor == _NONE:
            # Announced in every burst once the board has run a calibration
            # command since it booted (§4.11, §4.12); never configured, never
            # waited for. It is the board's word that a calibration ran.
            self._none_announcements += 1
            self._board_calibrated = True
            return
        key = SensorKey(md.sensor, md.instance)  # absent instance reads as INSTANCE_1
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
        self._heard.add(key)
        sensor = self._sensors.get(key)
        # It may have waited in the host as long as its gap (_check_tick).
        solicited = now - self._host_gap <= self._solicited_until
        if (
            sensor is not None
            and sensor.state is not S.LOST
            and not solicited
            and now - self._last_reset_at > self.settings.solicit_window
        ):
            self._board_reset(now, ResetCause.UNSOLICITED_METADATA, self._max_tick, tick)
        repeated = sensor is not None and sensor.state is not S.LOST
        if sensor is None:
            settings = self.settings.for_sensor(key)
            if (
                (self._host_calibrated or self._board_calibrated)
                and settings.required
                and key not in self.settings.sensors  # a table of its own: as it says
            ):
                # First heard of after a calibration command (ours, or one the
                # board's NONE tells of; NONE comes first in a burst): the
                # firmware then announces every entry, fitted or not (§4.11).
                # Not a failure if it never streams; a fitted sensor always
                # does, even an empty sub-message when its read fails (§4.7).
                settings = dataclasses.replace(settings, required=False)
            sensor = _Sensor(key, settings, info)
            self._sensor_machine.add_model(sensor)
            self._sensors[key] = sensor
            self._sensor_changed(sensor, None, now, "announced")
        sensor.info = info
        sensor.init_failed = info.init_failed
        self._events.append(SensorAnnounced(now, info, repeated, tick))
        if not sensor.settings.enabled:
            if sensor.state is S.ANNOUNCED:
                self._sensor_fire(sensor, "disable", now, "disabled in settings")
            return
        if info.init_failed:
            self._cancel_cfg(sensor)
            sensor.retry_at = None  # no slow retry either: no cfg is sent to it
            self._sensor_fire(sensor, "announce_failed", now, "board reports init_failed")
            return
        if sensor.state in (S.LOST, S.FAILED):
            # Back after a loss, or announced healthy after init_failed or
            # unanswered cfgs: a fresh start for this sensor.
            sensor.cfg_attempts = 0
            sensor.retry_at = None
            sensor.cfg_owed = True
            self._sensor_fire(sensor, "announce", now, "announced")
        else:
            self._sensor_fire(sensor, "announce", now, "announced again")
        if sensor.state is S.ANNOUNCED and self._host.state is not H.CALIBRATING:
            self._queue_cfg(sensor)

    def _on_sample(self, key: SensorKey, msg: SensorData, tick: int, now: float) -> None:
        sensor = self._sensors.get(key)
        if sensor is None:
            if not self.settings.for_sensor(key).enabled:
                # Disabled and not announced (yet): the board streams every
                # entry after STOP_CALIBRATION, and keeps doing so into the
                # next session (§4.11). Counted, never published.
                self._disabled_samples += 1
                return
            # The board streams a sensor we were not told about (it kept our
            # cfg across a host restart, or STOP_CALIBRATION woke an absent
            # one, §4.8): the data is valid, so pass it on, and ask.
            self._unannounced += 1
            if self._host.state is not H.DISCOVERY and now > self._solicited_until:
                self._want_metadata = True
                self._solicited_until = now + self.settings.solicit_window
            self._events.append(Sample(now, key, tick, msg, None))
            return
        state = sensor.state
        if state is S.DISABLED:
            sensor.samples += 1
            self._disabled_samples += 1
            return
        if state is S.STREAMING:
            self._measure(sensor, tick)
        else:
            if sensor.gap_from is not None:
                self._close_gap(sensor, tick, now)
            sensor.last_tick = tick
        sensor.last_sample_at = now
        sensor.samples += 1
        # A sample proves a cfg worked; the table's conditions say when it
        # does not (ours has not left yet, or the board reports init_failed).
        if self._sensor_fire(sensor, "sample", now, "first sample"):
            sensor.cfg_attempts = 0
            sensor.retry_at = None
            sensor.ewma_period_ms = None
            sensor.deltas.clear()
            self._cancel_cfg(sensor)
        self._events.append(Sample(now, key, tick, msg, sensor.info))

    @staticmethod
    def _measure(sensor: _Sensor, tick: int) -> None:
        """Rate and loss from the board's ticks, at the period it really delivers.

        The asked period is only an upper bound on the rate (a P2 board with
        five sensors at 10 Hz delivers about 7.3 Hz, §4.11): a gap is a tick
        delta of 1.5 or more times the median of the recent deltas, and only a
        gap counts samples lost.
        """
        last = sensor.last_tick
        if last is None:
            sensor.last_tick = tick
            return
        delta = (tick - last) & 0xFFFF_FFFF
        if not 0 < delta < 2**31:
            return  # a repeat, or a tick from before the last one (a delayed frame)
        sensor.last_tick = tick
        deltas = sensor.deltas
        # A delta of 1.5 typical periods or more (round() >= 2) is a gap.
        missed = max(0, round(delta / sorted(deltas)[len(deltas) // 2]) - 1) if deltas else 0
        deltas.append(delta)
        sensor.samples_lost += missed
        if sensor.longest_gap_ms is None or delta > sensor.longest_gap_ms:
            sensor.longest_gap_ms = delta
        # Samples lost do not count towards the period the board delivers.
        period = delta / (missed + 1)
        ewma = sensor.ewma_period_ms
        sensor.ewma_period_ms = period if ewma is None else ewma + 0.2 * (period - ewma)

    def _open_gap(self, sensor: _Sensor) -> None:
        """The sensor's data stops without our asking: remember where, to count the loss."""
        if sensor.gap_from is not None or sensor.last_sample_at is None:
            return
        if sensor.state not in (S.STREAMING, S.STALE, S.CONFIGURING):
            return
        deltas = sensor.deltas
        # The period the board delivered (not the asked one, §4.11), else the asked one.
        period = float(sorted(deltas)[len(deltas) // 2]) if deltas else float(sensor.period_ms)
        sensor.gap_from = (sensor.last_tick, sensor.last_sample_at, period, self._resets)

    def _close_gap(self, sensor: _Sensor, tick: int, now: float) -> None:
        """The first sample after an interruption: count the samples it cost.

        By the board's ticks when they run on across the gap (an unplug, a
        stale stream, a host pause); by the host's clock when the board
        restarted in between (a reset was seen, or the tick advanced less than
        the host's clock allows), the tick having started again.
        """
        assert sensor.gap_from is not None
        last_tick, last_at, period, resets = sensor.gap_from
        sensor.gap_from = None
        host_ms = (now - last_at) * 1000.0
        delta = (tick - last_tick) & 0xFFFF_FFFF if last_tick is not None else None
        # The tick ran on if it advanced as the host's clock did, give or take
        # the latency reset_tolerance allows and what the host's own gap hid
        # (a board that power-cycled while unplugged restarts it: less).
        slack_ms = (self.settings.reset_tolerance + self._host_gap) * 1000.0
        by_ticks = (
            delta is not None
            and resets == self._resets
            and 0 < delta < 2**31
            and host_ms - slack_ms <= delta <= host_ms + slack_ms
        )
        gap_ms = float(delta) if by_ticks and delta is not None else max(0.0, host_ms)
        missed = max(0, round(gap_ms / period) - 1) if period > 0 else 0
        sensor.samples_lost += missed
        gap = round(gap_ms)
        if sensor.longest_gap_ms is None or gap > sensor.longest_gap_ms:
            sensor.longest_gap_ms = gap
        if missed:
            _log.info(
                "samples_lost",
                sensor=str(sensor.key),
                lost=missed,
                gap_s=round(gap_ms / 1000.0, 3),
                basis="board ticks" if by_ticks else "host clock (the board restarted)",
            )

    # ------------------------------------------------------------------ internals: recovery

    def _new_board_session(self, *, rebooted: bool) -> None:
        """A board we know nothing about yet: the port opened, or it rebooted.

        ``rebooted``: it booted while we watched, so no calibration command
        but ours can have reached it since.
        """
        self._host_calibrated = False
        self._board_calibrated = False
        self._board_rebooted = rebooted
        self._board_streams_unknown = False

    def _board_reset(
        self, now: float, cause: ResetCause, last_tick: int | None, new_tick: int
    ) -> None:
        self._resets += 1
        self._last_reset_at = now
        self._events.append(BoardReset(now, cause, last_tick, new_tick))
        _log.warning("board_reset", cause=cause.value, last_tick=last_tick, new_tick=new_tick)
        self._commands.clear()  # calibration steps are meaningless after a reset
        self._new_board_session(rebooted=True)
        if (
            self._start_sent_at is not None
            and now - self._start_sent_at <= self.settings.solicit_window
        ):
            # A START_x left around the reset: the rebooted board may have
            # processed it and stopped every other sensor, ignoring our cfgs
            # until a STOP. Send one first, so that the board's state is known.
            self._stop_reason = "after a reset"
        self._start_sent_at = None
        self._reconfigure_all(now, f"board reset ({cause.value})", None)
        self._host_fire("board_reset", now, f"board reset ({cause.value})")
        # Ask what the rebooted board has (sensors may have failed or
        # recovered), once the cfgs that restart the data have left.
        self._want_refresh = True

    def _board_left_calibrating(self, sensor: _Sensor) -> None:
        """A required cfg went unanswered: the board may still be calibrating. End it.

        A board left in calibration by an earlier session (a killed
        ``calibrate``) keeps every sensor but the target STOPPED and ignores
        their cfgs until STOP_CALIBRATION (§4.2, §4.8), and neither side says
        so. A healthy board answers every cfg of an announced sensor with data,
        even an empty sub-message when the read fails (§4.7), so a required
        sensor's unanswered cfg, in a board session that began with the port
        opening (a board seen rebooting has every sensor INITIALIZED) and in
        which we sent no calibration command, is the sign. One lost cfg is not
        enough: a STOP costs every configured rate (10 Hz until each cfg is
        re-sent, one a second). So the sign must be corroborated:

        * NONE announced: a calibration command ran since the board booted.
          A sensor the board then leaves silent is STOPPED, unless it is a
          TSYS01, which may simply be absent: after any calibration command,
          ended or not, the board announces its absent hardware too, and
          that never answers (§4.11). Every other type answers when fitted,
          and says so when not (§4.2, §4.5: a Bar30 init_failed, an Atlas
          chip's absence stops the board, a C-FLUOR is read whatever is on
          its input; the AML is optional).
        * Without NONE (its frame may have been lost), the same sensor's
          second unanswered cfg (its first, if it has only one).

        Data under a tag this schema lacks rules it out: a board left
        calibrating streams only its target, an Atlas chip on a known tag, so
        the unanswered sensor is probably the one whose payload comes on that
        tag (§4.12).

        The engine then sends STOP_CALIBRATION, once per board session; the
        board runs every sensor at 10 Hz and every cfg is re-sent. Called only
        outside CALIBRATING (no cfg timer runs then).
        """
        if (
            not self.settings.for_sensor(sensor.key).required  # as configured
            or self._host_calibrated  # ours, or the STOP this sent: once per session
            or self._board_rebooted  # seen booting: nothing but ours since
            or self._board_streams_unknown  # data on an unknown tag: not calibrating
            or self._stop_reason is not None  # a STOP waits already
        ):
            return
        if self._board_calibrated:
            if sensor.key.sensor == _TSYS01:
                return
            detail = "NONE announced and a cfg unanswered"
        else:
            if sensor.cfg_attempts < min(2, sensor.settings.max_cfg_attempts):
                return
            detail = f"{sensor.cfg_attempts} cfgs unanswered"
        self._calibrations_ended += 1
        self._stop_reason = "ending a calibration the board may have been left in"
        _log.warning(
            "board_left_calibrating",
            sensor=str(sensor.key),
            none_announced=self._board_calibrated,
            detail=f"{detail}: sending STOP_CALIBRATION",
        )

    def _reconfigure_all(self, now: float, reason: str, period_ms: int | None) -> None:
        """The board forgot or overrode every cfg: send each one again.

        ``period_ms`` is what the board runs every sensor at until its cfg
        arrives (10 Hz after STOP_CALIBRATION), or None for "nothing" (reset).
        """
        for sensor in self._sensors.values():
            if period_ms is None:
                self._open_gap(sensor)  # a reset: its data stopped without our asking
            sensor.restart_rate()
            sensor.period_ms = period_ms or sensor.settings.period_ms
            if sensor.state in (S.DISABLED, S.LOST):
                continue
            self._sensor_fire(sensor, "reconfigure", now, reason)
            if sensor.state is S.FAILED:
                continue  # the board reports init_failed: the table keeps it FAILED
            sensor.cfg_attempts = 0
            sensor.retry_at = None
            sensor.cfg_owed = True
            self._queue_cfg(sensor)

    def _lose_all(self, now: float, reason: str) -> None:
        # Its cfg attempts and retry start afresh when it is announced again;
        # the caller clears the send queue (_clear_schedule).
        for sensor in self._sensors.values():
            self._open_gap(sensor)
            sensor.restart_rate()
            sensor.period_ms = sensor.settings.period_ms
            self._sensor_fire(sensor, "lose", now, reason)

    def _start_discovery(self, now: float) -> None:
        # The first ask goes now (``_want_metadata``); the timer is for the next.
        first, most = self.settings.discovery_backoff
        self._next_discovery_at = now + first
        self._discovery_interval = min(first * 2, most)
        self._last_announce_at = None
        self._next_refresh_at = None
        self._want_metadata = True
        self._heard = set()
        self._heard_before = set()
        self._discovery_errors = 0
        self._discovery_retries_left = self.settings.discovery_retries
        self._recheck_pending = False
        self._recheck_at = None

    # ------------------------------------------------------------------ internals: timers

    def _run(self, now: float) -> list[Event]:
        state = self._host.state
        if state in (H.IDLE, H.BOOTLOADER):
            return self._drain()
        if state is H.DISCOVERY:
            self._discovery_timers(now)
        elif self._next_refresh_at is None:
            # Discovery can end without its quiet period (a START_x sent while
            # discovering goes straight to CALIBRATING): the refresh, which
            # finds a sensor whose announcement was lost, must run all the same.
            self._schedule_refresh(now)
        elif now >= self._next_refresh_at:
            self._want_refresh = True
            self._schedule_refresh(now)
        if state is not H.DISCOVERY and self._recheck_at is not None and now >= self._recheck_at:
            self._check_discovery(now)
        self._sensor_timers(now)
        self._silence_timer(now)
        self._evaluate_host(now)
        self._schedule(now)
        return self._drain()

    def _discovery_timers(self, now: float) -> None:
        if self._last_announce_at is not None:
            if now >= self._last_announce_at + self.settings.discovery_quiet:
                self._host_fire("discovered", now, f"{len(self._heard)} sensor(s) announced")
                self._last_announce_at = None
                self._next_discovery_at = None
                self._schedule_refresh(now)
                self._check_discovery(now)
            return
        if self._next_discovery_at is not None and now >= self._next_discovery_at:
            self._want_metadata = True
            self._heard = set()
            self._discovery_errors = 0
            self._next_discovery_at = now + self._discovery_interval
            self._discovery_interval = min(
                self._discovery_interval * 2, self.settings.discovery_backoff[1]
            )

    def _check_discovery(self, now: float) -> None:
        """Discovery is over: ask again at once if a sensor was probably missed.

        Missed: one known before (announced, then the port or the board went
        away: LOST now), or listed in the settings and enabled, was not heard;
        or a frame was lost to corruption during the burst (it may have been an
        announcement). Bounded by ``discovery_retries``; paced as always. A
        second burst that brings a sensor missing from the first is a loss too,
        so the check runs again after each repeat.
        """
        repeat = self._recheck_at is not None
        self._recheck_at = None
        expected = {k for k, s in self._sensors.items() if s.state is S.LOST}
        expected |= {k for k, v in self.settings.sensors.items() if v.enabled}
        missing = expected - self._heard
        late = self._heard - self._heard_before if repeat else set()  # in a repeat's burst only
        errors = self._discovery_errors
        self._discovery_errors = 0
        if not (missing or errors or late) or self._discovery_retries_left <= 0:
            return
        self._discovery_retries_left -= 1
        self._want_metadata = True
        self._recheck_pending = True
        _log.info(
            "discovery_repeated",
            missing=sorted(str(k) for k in missing),
            late=sorted(str(k) for k in late),
            frame_errors=errors,
        )

    def _schedule_refresh(self, now: float) -> None:
        interval = self.settings.metadata_refresh_interval
        self._next_refresh_at = now + interval if interval > 0 else None

    def _sensor_deadline(self, s: _Sensor) -> float | None:
        if s.key in self._cfg_queue:
            return None  # the scheduler's deadline covers it
        if self._host.state is H.CALIBRATING and s.state is not S.STREAMING:
            return None  # no cfg goes out while calibrating
        if s.state in (S.CONFIGURING, S.STALE, S.SILENT) and s.cfg_sent_at is not None:
            if s.state is S.SILENT and s.cfg_attempts >= s.settings.max_cfg_attempts:
                return None  # announced, no data: no more cfgs
            return s.cfg_sent_at + s.response_timeout()
        if s.state is S.STREAMING and s.last_sample_at is not None:
            return s.last_sample_at + s.settings.stale_timeout(s.period_ms)
        if s.state is S.FAILED and s.retry_at is not None:
            return s.retry_at
        return None

    def _sensor_timers(self, now: float) -> None:
        # Each timer fires at now >= the very sum _sensor_deadline returns, so
        # that a tick at next_deadline() always does what it was due for.
        calibrating = self._host.state is H.CALIBRATING
        for s in self._sensors.values():
            if s.key in self._cfg_queue:
                continue  # the scheduler will send it
            state = s.state
            if state is S.STREAMING:
                if (
                    s.last_sample_at is not None
                    and now >= s.last_sample_at + s.settings.stale_timeout(s.period_ms)
                ):
                    self._open_gap(s)
                    self._sensor_fire(
                        s, "stale", now, f"no sample for {now - s.last_sample_at:.1f} s"
                    )
                    s.cfg_attempts = 0
                    if not calibrating:
                        self._queue_cfg(s)
            elif state in (S.CONFIGURING, S.STALE, S.SILENT):
                if calibrating or s.cfg_sent_at is None:
                    continue
                if now < s.cfg_sent_at + s.response_timeout():
                    continue
                if state is S.CONFIGURING:
                    # A STOP, if one goes, leaves before the cfg queued below.
                    self._board_left_calibrating(s)
                if s.cfg_attempts >= s.settings.max_cfg_attempts:
                    if state is S.CONFIGURING and not s.settings.required:
                        # Optional even at its last cfg: announced, no data.
                        self._sensor_fire(s, "no_data", now, "optional; no sample after its cfg")
                    elif state is not S.SILENT:
                        s.retry_at = now + s.settings.failed_retry_interval
                        self._sensor_fire(
                            s, "give_up", now, f"no sample after {s.cfg_attempts} cfg(s)"
                        )
                    continue
                if state is S.CONFIGURING and not s.settings.required:
                    self._sensor_fire(s, "no_data", now, "optional; no sample after its cfg")
                self._queue_cfg(s)
            elif (
                state is S.FAILED
                and s.retry_at is not None
                and now >= s.retry_at
                and not calibrating
            ):
                s.retry_at = None
                # One more try; unanswered, it gives up again at once.
                s.cfg_attempts = s.settings.max_cfg_attempts - 1
                self._queue_cfg(s)

    def _silence_timer(self, now: float) -> None:
        if self._host.state is H.DISCOVERY:
            return
        # Only a board that was streaming can fall silent: while sensors are
        # merely configuring, their own cfg timeouts decide (and a sensor that
        # never answers must end FAILED, not loop through re-discovery).
        if not any(s.state in (S.STREAMING, S.STALE) for s in self._sensors.values()):
            return
        base = self._last_frame_at if self._last_frame_at is not None else self._connected_at
        if base is None or now < base + self.settings.silence_timeout:
            return
        self._host_fire("silence", now, f"no valid frame for {now - base:.1f} s")
        self._lose_all(now, "board silent")
        self._clear_schedule()
        self._start_discovery(now)

    def _evaluate_host(self, now: float) -> None:
        state = self._host.state
        if state not in (H.CONFIGURING, H.STREAMING):
            return
        # SILENT (announced, no data: optional) holds nothing up, as FAILED does not.
        active = [s for s in self._sensors.values() if s.state not in _S_SETTLED]
        all_streaming = bool(active) and all(s.state is S.STREAMING for s in active)
        if state is H.CONFIGURING and all_streaming:
            self._host_fire("all_streaming", now, f"{len(active)} sensor(s) streaming")
        elif state is H.STREAMING and not all_streaming:
            waiting = ", ".join(str(s.key) for s in active if s.state is not S.STREAMING)
            self._host_fire("degraded", now, f"not streaming: {waiting}")

    # ------------------------------------------------------------------ internals: sending

    def _has_work(self) -> bool:
        return bool(
            self._stop_reason is not None
            or self._want_metadata
            or self._cfg_queue
            or self._want_refresh
            or self._commands
        )

    def _queue_cfg(self, sensor: _Sensor) -> None:
        self._cfg_queue[sensor.key] = None

    def _cancel_cfg(self, sensor: _Sensor) -> None:
        self._cfg_queue.pop(sensor.key, None)

    def _clear_schedule(self) -> None:
        # (the metadata wishes need no clearing: what follows is IDLE or
        # BOOTLOADER, which send nothing, or a discovery, whose first request
        # clears them)
        self._stop_reason = None
        self._cfg_queue.clear()
        self._commands.clear()

    def _queue_command(self, req: SensorRequest, what: str) -> None:
        # (the caller checked that a board is connected: _require_command_version)
        if len(self._commands) >= self.settings.max_queued_requests:
            raise CommandRefused(f"{what}: {len(self._commands)} commands already queued")
        self._commands.append(_Command(req, what))

    def _schedule(self, now: float) -> None:
        # One frame per min_send_interval, highest priority first: the board
        # processes one request per second from a queue, and a second frame
        # in the same idle window is lost (§2.4, §4.4). Priorities: metadata
        # (nothing works without it), then cfgs, then a metadata refresh, then
        # commands.
        if self._out or now < self._last_send + self.settings.min_send_interval:
            return
        while self._has_work():
            if self._stop_reason is not None:
                req = SensorRequest(calibration_type="STOP_CALIBRATION")
                what = f"calibration STOP_CALIBRATION ({self._stop_reason})"
                self._stop_reason = None
                if self._send(req, what, now):
                    self._after_command(req, now)
                    return
            elif self._want_metadata or (self._want_refresh and not self._cfg_queue):
                self._want_metadata = self._want_refresh = False
                req = SensorRequest(request_metadata=True)
                if self._send(req, "request_metadata", now):
                    self._solicited_until = now + self.settings.solicit_window
                    if self._recheck_pending and self._host.state is not H.DISCOVERY:
                        # What answers this request and was not heard before it left
                        # was missing from the earlier burst(s).
                        self._recheck_pending = False
                        self._recheck_at = now + self.settings.solicit_window
                        self._heard_before = set(self._heard)
                    return
            elif self._cfg_queue:
                key, _ = self._cfg_queue.popitem(last=False)
                sensor = self._sensors[key]
                # Sent or refused (EncodeError), ours is no longer on its way:
                # samples at the board's rate count from now on.
                sensor.cfg_owed = False
                if self._send(
                    self._cfg_request(sensor), f"cfg {key} {sensor.settings.sample_rate} Hz", now
                ):
                    sensor.cfg_attempts += 1
                    sensor.cfgs_sent += 1
                    sensor.cfg_sent_at = now
                    sensor.period_ms = sensor.settings.period_ms
                    if sensor.state in (S.ANNOUNCED, S.FAILED):
                        self._sensor_fire(sensor, "send_cfg", now, "cfg sent")
                    return
            else:
                cmd = self._commands.popleft()
                if self._send(cmd.request, cmd.what, now):
                    self._after_command(cmd.request, now)
                    return

    def _cfg_request(self, sensor: _Sensor) -> SensorRequest:
        cfg = Configuration(sensor=sensor.key.sensor)  # type: ignore[arg-type]
        cfg.sample_freq = float(sensor.settings.sample_rate)
        if sensor.key.sensor == C_FLUOR:
            # All three, in this order, always: P2 boards read them by
            # position, P3 boards by key (§4.6, §6.2 #14).
            coeffs = sensor.settings.fluorometer or FluorometerCoefficients()
            for k, v in coeffs.cfg_pairs():
                cfg.cfg.add(key=k, value=v)
        if sensor.key.instance != 1:
            # Only P3 boards know the field; omitted means instance 1 (§9.1 #5).
            cfg.instance = sensor.key.instance  # type: ignore[assignment]
        req = SensorRequest()
        req.cfg.CopyFrom(cfg)
        return req

    def _send(self, req: SensorRequest, what: str, now: float) -> bool:
        req.time = max(0, int((now + self._epoch_offset) * 1_000_000))
        try:
            frame = encode_request(req, avoid_zero_crc_lsb=self.settings.avoid_zero_crc_lsb)
        except EncodeError as exc:
            # A settings value (e.g. a huge fluorometer string) made a frame the
            # board cannot take: report it, never send it.
            _log.error("request_not_sent", what=what, error=str(exc))
            self._events.append(
                FrameRejected(now, MessageError(MessageErrorKind.DECODE, f"{what}: {exc}"))
            )
            return False
        self._out += frame
        self._last_send = now
        self._requests_sent += 1
        self._events.append(CommandSent(now, what, len(frame), command_of(req)))
        return True

    def _after_command(self, req: SensorRequest, now: float) -> None:
        if req.HasField("mcu_command"):
            self._host_fire("enter_bootloader", now, "ENTER_BOOTLOADER_MODE sent")
            self._clear_schedule()
            return
        if not req.HasField("calibration_type"):
            return
        ctype = req.calibration_type
        # From now on the board announces NONE and every entry (§4.11).
        self._host_calibrated = True
        # Every calibration command is answered by a full metadata burst.
        self._solicited_until = now + self.settings.solicit_window
        target = _START_TARGETS.get(ctype)
        # No cfg waits here to be cancelled: a command leaves only when no cfg
        # does (_schedule's priorities).
        self._start_sent_at = now if target is not None else None
        if target is not None:
            self._host_fire("start_calibration", now, CalibrationType.Name(ctype))
            for s in self._sensors.values():
                s.gap_from = None  # stopped, or slowed to 1 Hz, as we asked: no loss
                if s.key.sensor == target:
                    s.period_ms = _CALIBRATION_PERIOD_MS
                    s.restart_rate()
                    if s.state is S.STOPPED:
                        # Stopped by an earlier START for another chip: the
                        # board streams it again now, at 1 Hz; no cfg of ours
                        # goes out until STOP_CALIBRATION.
                        s.cfg_owed = False
                        self._sensor_fire(
                            s, "reconfigure", now, f"{CalibrationType.Name(ctype)} sent"
                        )
                else:
                    self._sensor_fire(s, "stop", now, f"{CalibrationType.Name(ctype)} sent")
        elif ctype == _STOP:
            self._host_fire("stop_calibration", now, "STOP_CALIBRATION sent")
            self._reconfigure_all(
                now, "STOP_CALIBRATION reset every rate to 10 Hz", _BOARD_DEFAULT_PERIOD_MS
            )

    # ------------------------------------------------------------------ internals: machines

    def _host_fire(self, trigger: str, now: float, reason: str) -> None:
        old = self._host.state
        if fire(self._host_machine, "host", self._host, trigger):
            self._state_since = now
            self._events.append(HostStateChanged(now, old, self._host.state, reason))
            _log.info("host_state", old=old.value, new=self._host.state.value, reason=reason)

    def _sensor_fire(self, sensor: _Sensor, trigger: str, now: float, reason: str) -> bool:
        """Fire ``trigger`` on one sensor; True if its state changed."""
        old = sensor.state
        if fire(self._sensor_machine, sensor.key, sensor, trigger):
            self._sensor_changed(sensor, old, now, reason)
            return True
        return False

    def _sensor_changed(
        self, sensor: _Sensor, old: SensorState | None, now: float, reason: str
    ) -> None:
        self._events.append(SensorStateChanged(now, sensor.key, old, sensor.state, reason))
        _log.info(
            "sensor_state",
            sensor=str(sensor.key),
            old=old.value if old else None,
            new=sensor.state.value,
            reason=reason,
        )

    def _require_talking(self, what: str) -> None:
        if self._host.state in (H.IDLE, H.BOOTLOADER):
            raise CommandRefused(f"{what}: not allowed in host state {self._host.state.value}")

    def _require_command_version(self, what: str) -> None:
        self._require_talking(what)
        version = self._board_version
        if version is None:
            raise CommandRefused(
                f"{what}: the board's firmware version is unknown (no announcement yet); "
                "calibration numbering differs between versions, so nothing is sent"
            )
        if version < _MIN_COMMAND_VERSION:
            raise CommandRefused(
                f"{what}: board firmware version {version} uses another CalibrationType "
                f"numbering; commands need version >= {_MIN_COMMAND_VERSION}"
            )

    @staticmethod
    def _check_enum(enum_type: object, value: int, what: str) -> str:
        try:
            name: str = enum_type.Name(value)  # type: ignore[attr-defined]
        except ValueError:
            raise CommandRefused(f"{what} {value} is not a known value") from None
        return name

    def _drain(self) -> list[Event]:
        events = self._events
        self._events = []
        return events
